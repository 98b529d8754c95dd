"""Robot description files.

The arm models come from robosuite's assets (MJCF and meshes): ``Kinova3`` (the Kinova
Gen3, the same kinematics as the real arm) and ``Panda`` (the Franka Emika Panda, without a
gripper). We read the files from the installed robosuite package so the meshes are never
copied into this repository.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

DATA_DIR = Path(__file__).parent / "data"


def robosuite_robot_xml(folder: str) -> Path:
    """Path of robosuite's ``models/assets/robots/<folder>/robot.xml`` (meshes next to it)."""
    # find the package without importing it (robosuite's import is slow and chatty)
    spec = importlib.util.find_spec("robosuite")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError("robosuite is not installed: pip install 'robosuite>=1.5,<1.6'")
    path = Path(spec.origin).parent / "models/assets/robots" / folder / "robot.xml"
    if not path.exists():
        raise FileNotFoundError(
            f"robosuite's {folder} model is missing at {path}; reinstall robosuite>=1.5,<1.6"
        )
    return path


def kinova3_xml_path() -> Path:
    """Path of robosuite's Kinova3 ``robot.xml`` (meshes are next to it)."""
    return robosuite_robot_xml("kinova3")


def panda_xml_path() -> Path:
    """Path of robosuite's Panda ``robot.xml`` (the arm alone; meshes are next to it)."""
    return robosuite_robot_xml("panda")


def kinematic_mjcf(xml_path: Path) -> str:
    """The MJCF text with mesh assets and mesh geoms removed.

    pytorch-kinematics only needs bodies, joints and frames; without the meshes it parses the
    file without resolving asset paths.
    """
    text = Path(xml_path).read_text()
    text = re.sub(r"<asset>.*?</asset>", "", text, flags=re.S)
    text = re.sub(r"<geom[^>]*mesh=\"[^\"]*\"[^>]*/>", "", text)
    return text
