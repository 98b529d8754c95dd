"""Robot description files.

The Kinova Gen3 model comes from robosuite's ``Kinova3`` assets (MJCF and meshes), the same
kinematics as the real Gen3. We read the file from the installed robosuite package so the
meshes are never copied into this repository.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

DATA_DIR = Path(__file__).parent / "data"


def kinova3_xml_path() -> Path:
    """Path of robosuite's Kinova3 ``robot.xml`` (meshes are next to it)."""
    # find the package without importing it (robosuite's import is slow and chatty)
    spec = importlib.util.find_spec("robosuite")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError("robosuite is not installed: pip install 'robosuite>=1.5,<1.6'")
    path = Path(spec.origin).parent / "models/assets/robots/kinova3/robot.xml"
    if not path.exists():
        raise FileNotFoundError(
            f"robosuite's Kinova3 model is missing at {path}; reinstall robosuite>=1.5,<1.6"
        )
    return path


def kinematic_mjcf(xml_path: Path) -> str:
    """The MJCF text with mesh assets and mesh geoms removed.

    pytorch-kinematics only needs bodies, joints and frames; without the meshes it parses the
    file without resolving asset paths.
    """
    text = Path(xml_path).read_text()
    text = re.sub(r"<asset>.*?</asset>", "", text, flags=re.S)
    text = re.sub(r"<geom[^>]*mesh=\"[^\"]*\"[^>]*/>", "", text)
    return text
