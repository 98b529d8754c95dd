"""tactic: contact-centric whole-arm manipulation (the TACTIC controller and its tooling)."""

import os

# MuJoCo picks its OpenGL backend when it is first imported: default to headless EGL
# before any submodule imports mujoco (set MUJOCO_GL yourself to use another backend)
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
