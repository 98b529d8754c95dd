"""Overhead RGB-D camera with ground-truth segmentation, rendered by MuJoCo.

Conventions: intrinsics ``K`` follow :func:`tactic.envs.proximity.intrinsics_from_fovy`
(pixel centres at integer coordinates); the camera frame is OpenCV's (x right, y down,
z forward). ``T_base_cam`` (4, 4) maps camera-frame points to the robot base frame and is
fixed for an environment (the paper's base-to-camera extrinsic).
"""

from __future__ import annotations

import atexit
import os
import weakref

import mujoco
import numpy as np

from tactic.envs.proximity import intrinsics_from_fovy

# MuJoCo camera frame (x right, y up, looking along -z) -> OpenCV camera frame
_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def ensure_gl_backend() -> None:
    """Default to software EGL off-screen rendering when no backend was chosen."""
    os.environ.setdefault("MUJOCO_GL", "egl")


class Camera:
    """Renders RGB (H, W, 3) uint8, depth (H, W) float32 metres and segmentation (H, W).

    Args:
        model: compiled scene.
        camera: camera id in ``model``.
        height, width: image size, px.
        geom_class: (ngeom,) class id per geom (see :mod:`tactic.keys`).
    """

    def __init__(
        self, model: mujoco.MjModel, camera: int, height: int, width: int, geom_class: np.ndarray
    ) -> None:
        ensure_gl_backend()
        self.model, self.camera = model, camera
        self.height, self.width = height, width
        self.K = intrinsics_from_fovy(float(model.cam_fovy[camera]), height, width)
        self._geom_class = np.concatenate([geom_class, [0]])  # index -1 -> background
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        _register_for_exit(self._renderer)
        self._opt = mujoco.MjvOption()  # default groups: sites of group 3/4 stay hidden

    def extrinsic(self, data: mujoco.MjData) -> np.ndarray:
        """``T_base_cam`` (4, 4): OpenCV camera frame -> base frame."""
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[self.camera].reshape(3, 3) @ _MJ_TO_CV
        T[:3, 3] = data.cam_xpos[self.camera]
        return T

    def render(self, data: mujoco.MjData, rgb: bool = True) -> dict[str, np.ndarray]:
        """Render the current state (``data`` must have had ``mj_forward``/``mj_step``)."""
        r = self._renderer
        out = {}
        if rgb:
            r.update_scene(data, camera=self.camera, scene_option=self._opt)
            out["rgb"] = r.render().copy()
        r.enable_depth_rendering()
        r.update_scene(data, camera=self.camera, scene_option=self._opt)
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        # MuJoCo reports the far plane where nothing was hit
        depth[depth >= 0.99 * self.model.stat.extent * self.model.vis.map.zfar] = 0.0
        out["depth"] = depth
        r.enable_segmentation_rendering()
        r.update_scene(data, camera=self.camera, scene_option=self._opt)
        seg = r.render()
        r.disable_segmentation_rendering()
        ids = np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)
        out["segmentation"] = self._geom_class[ids].astype(np.int64)
        return out

    def close(self) -> None:
        self._renderer.close()


_OPEN: weakref.WeakSet = weakref.WeakSet()


def _close_open_renderers() -> None:
    for renderer in list(_OPEN):
        renderer.close()


def _register_for_exit(renderer: mujoco.Renderer) -> None:
    """Close renderers at exit before MuJoCo's EGL module terminates the display.

    ``atexit`` runs hooks last-in first-out; MuJoCo registers ``eglTerminate`` when its EGL
    module is imported (during the first ``Renderer``), so registering afterwards runs first.
    """
    if not _OPEN and not getattr(_register_for_exit, "done", False):
        atexit.register(_close_open_renderers)
        _register_for_exit.done = True
    _OPEN.add(renderer)
