"""Small rotation helpers shared by the scenes, the environments and the benches (NumPy).

Quaternions are ``(w, x, y, z)`` (MuJoCo's and :mod:`tactic.keys`' order); rotation matrices
map frame coordinates to base coordinates (columns are the frame's axes).

Examples:
    >>> import numpy as np
    >>> mat_to_quat(np.eye(3))
    array([1., 0., 0., 0.])
    >>> Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    >>> round(rotation_angle(np.eye(3), Rz), 6)  # 90 degrees about z
    1.570796
"""

from __future__ import annotations

import mujoco
import numpy as np


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) float64, ``(w, x, y, z)``, of a rotation matrix ``R`` (3, 3).

    MuJoCo's ``mju_mat2Quat``: the same numbers the simulator itself writes for a body.
    """
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(-1))
    return q


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Geodesic angle (rad, in [0, pi]) between rotations ``Ra`` and ``Rb`` (3, 3) each."""
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


__all__ = ["mat_to_quat", "rotation_angle"]
