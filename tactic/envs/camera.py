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
        skip_overdrawn: do not draw the geom groups that later identical geoms cover
            (:func:`overdrawn_groups`; the images are the same, rendering is about twice as
            fast for a robot with visual and collision copies of its meshes).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: int,
        height: int,
        width: int,
        geom_class: np.ndarray,
        skip_overdrawn: bool = True,
    ) -> None:
        ensure_gl_backend()
        self.model, self.camera = model, camera
        self.height, self.width = height, width
        self.K = intrinsics_from_fovy(float(model.cam_fovy[camera]), height, width)
        self._geom_class = np.concatenate([geom_class, [0]])  # index -1 -> background
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        _register_for_exit(self._renderer)
        self._opt = mujoco.MjvOption()  # default groups: sites of group 3/4 stay hidden
        # geom groups drawn over entirely by later identical geoms (a robot's visual meshes
        # under its collision copies): not drawing them leaves every pixel as it was
        self.hidden_groups = overdrawn_groups(model, self._opt) if skip_overdrawn else []
        for g in self.hidden_groups:
            self._opt.geomgroup[g] = 0

    def extrinsic(self, data: mujoco.MjData) -> np.ndarray:
        """``T_base_cam`` (4, 4): OpenCV camera frame -> base frame."""
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[self.camera].reshape(3, 3) @ _MJ_TO_CV
        T[:3, 3] = data.cam_xpos[self.camera]
        return T

    def render(self, data: mujoco.MjData, rgb: bool = True) -> dict[str, np.ndarray]:
        """Render the current state (``data`` must have had ``mj_forward``/``mj_step``).

        Two rasterisations instead of three: MuJoCo draws depth in segmentation mode anyway,
        so one segmentation-mode pass is read back for both the id colours and the depth
        buffer (:meth:`render_reference` is the three-pass path through ``mujoco.Renderer``'s
        public API; the tests check both agree exactly).
        """
        r = self._renderer
        ctx = getattr(r, "_mjr_context", None)
        if ctx is None or not hasattr(r, "_scene") or not hasattr(r, "_rect"):
            return self.render_reference(data, rgb)  # a mujoco without these internals
        out = {}
        r.update_scene(data, camera=self.camera, scene_option=self._opt)
        if rgb:
            out["rgb"] = r.render().copy()
        scene, rect = r._scene, r._rect
        flags = scene.flags.copy()
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        if getattr(r, "_gl_context", None):
            r._gl_context.make_current()
        mujoco.mjr_render(rect, scene, ctx)
        ids3 = np.empty((self.height, self.width, 3), np.uint8)
        zbuf = np.empty((self.height, self.width), np.float32)
        mujoco.mjr_readPixels(ids3, zbuf, rect, ctx)
        np.copyto(scene.flags, flags)
        if getattr(r, "_gl_context", None):  # EGL/OSMesa images come bottom-up
            ids3, zbuf = ids3[::-1], zbuf[::-1]
        out["depth"] = self._metric_depth(zbuf)
        segid = (
            ids3[..., 0].astype(np.int64)
            + (ids3[..., 1].astype(np.int64) << 8)
            + (ids3[..., 2].astype(np.int64) << 16)
        )
        # scene segid s is stored as s + 1 (0 = background) -> model geom id or -1
        lut = np.full(scene.ngeom + 2, -1, np.int64)
        for g in scene.geoms[: scene.ngeom]:
            if g.segid != -1 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid
        ids = lut[np.minimum(segid, len(lut) - 1)]
        out["segmentation"] = self._geom_class[ids].astype(np.int64)
        return out

    def _metric_depth(self, zbuf: np.ndarray) -> np.ndarray:
        """Reverse-Z window depth -> metric depth (m), 0 where nothing was hit."""
        extent = self.model.stat.extent
        znear = np.float32(self.model.vis.map.znear * extent)
        zfar = np.float32(self.model.vis.map.zfar * extent)
        c = -(zfar + znear) / (zfar - znear)
        d = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c, d = np.float32(-0.5) * c - np.float32(0.5), np.float32(-0.5) * d
        depth = (d / (zbuf.astype(np.float64) + c)).astype(np.float32)
        depth[depth >= 0.99 * extent * self.model.vis.map.zfar] = 0.0
        return depth

    def render_reference(self, data: mujoco.MjData, rgb: bool = True) -> dict[str, np.ndarray]:
        """Three-pass render through ``mujoco.Renderer``'s public API (reference path)."""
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


def overdrawn_groups(model: mujoco.MjModel, opt: mujoco.MjvOption) -> list[int]:
    """Visible geom groups whose every geom is covered exactly by a later-drawn twin.

    A twin is an opaque geom of a visible group on the same body with the same type, mesh,
    size, position and orientation, and a higher id: MuJoCo draws opaque geoms in id order
    with a ``<=`` depth test, so the later twin rasterises to the same fragments and
    overwrites every pixel of the earlier one in colour, depth and segmentation. Robots
    imported with a visual and a collision copy of each link mesh (robosuite's) draw their
    meshes twice; the earlier copies' group can be skipped with no change to any image
    (``tests/envs/test_camera.py`` checks the images are identical).

    Only whole groups are reported (an :class:`mujoco.MjvOption` hides groups, not geoms),
    and only groups holding at least one geom.
    """
    n = model.ngeom
    groups = np.asarray(model.geom_group)
    visible = np.asarray(opt.geomgroup, dtype=bool)
    in_view = (groups >= 0) & (groups < len(visible))
    in_view[in_view] = visible[groups[in_view]]
    key = np.concatenate(
        [
            model.geom_bodyid[:, None],
            model.geom_type[:, None],
            model.geom_dataid[:, None],
            model.geom_size,
            model.geom_pos,
            model.geom_quat,
        ],
        axis=1,
    )
    opaque = model.geom_rgba[:, 3] >= 1.0
    covered = np.zeros(n, dtype=bool)
    for g in range(n):
        if not in_view[g]:
            continue
        later = np.nonzero(in_view[g + 1 :] & opaque[g + 1 :])[0] + g + 1
        covered[g] = bool(np.any(np.all(key[later] == key[g], axis=1)))
    out = []
    for grp in np.unique(groups[in_view]):
        members = in_view & (groups == grp)
        if members.any() and covered[members].all():
            out.append(int(grp))
    return out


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
