"""A third-person camera for people: the whole scene, the pads coloured by force, the goal.

The observation camera (:mod:`tactic.envs.camera`) shows what the controller sees, 64 px
from straight above. :class:`ThirdPersonView` renders the same MuJoCo state for a person
watching an episode: a free camera (no change to the scene or its physics) looking at the
arm and the task's props from the side, every taxel pad drawn on the arm and coloured by
its force (:func:`force_colors`), contacts on links that no pad covers marked with orange
spheres whose size grows with their force, and the goal position drawn as a translucent
green sphere of the success radius with its orientation's axes (and, for a task whose goal
is a path to wipe, its points: white to do, green done).

Software EGL rendering is slow, so shadows and reflections are off and the scene's
``offsamples`` stays 0 (no MSAA), as for the observation camera; ``tactic bench env`` does
not include it, and nothing renders it unless asked (``tactic eval --video``, ``tactic
render``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tactic import keys
from tactic.envs.camera import _register_for_exit, ensure_gl_backend, overdrawn_groups

IDLE_RGBA = (0.35, 0.45, 0.65, 1.0)  # a pad below f_min
LOW_RGBA = (1.0, 0.85, 0.0, 1.0)  # a pad at f_min: yellow
HIGH_RGBA = (0.9, 0.05, 0.05, 1.0)  # a pad at F_safe: red
OVER_RGBA = (0.85, 0.0, 0.85, 1.0)  # a pad above F_safe: magenta
UNSENSED_RGBA = (1.0, 0.45, 0.0, 0.95)  # a contact on an uncovered link
GOAL_RGBA = (0.1, 0.85, 0.25, 0.35)
WIPE_RGBA = (1.0, 1.0, 1.0, 0.9)  # a point of a wipe path still to wipe
WIPED_RGBA = (0.1, 0.75, 0.2, 0.9)  # a wiped one


@dataclass
class ViewConfig:
    """A free MuJoCo camera (``mjCAMERA_FREE``) and the image size.

    The default looks down steeply at the Maze's pole field and the arm from the base's
    -y side, so that the layout, the arm, its contacts and the goal are all in the frame.
    """

    width: int = 854  # px (480p at 16:9)
    height: int = 480  # px
    lookat: tuple[float, float, float] = (0.35, 0.0, 0.25)  # m, base frame
    distance: float = 1.4  # m from ``lookat``
    azimuth: float = 60.0  # deg about +z (MuJoCo's convention: 90 looks along +y)
    elevation: float = -58.0  # deg, negative looks down (steep: fewer poles hide the arm)
    contact_radius: float = 0.012  # m, marker of a 0 N uncovered contact (grows with force)
    axis_length: float = 0.08  # m, the goal frame's axes
    wipe_radius: float = 0.008  # m, marker of a wipe path's point


def force_colors(forces: np.ndarray, f_min: float, f_safe: float) -> np.ndarray:
    """RGBA (n, 4) in [0, 1] per pad force (n,) N.

    Below ``f_min`` a pad is idle (:data:`IDLE_RGBA`); from ``f_min`` to ``f_safe`` its colour
    runs linearly from yellow (:data:`LOW_RGBA`) to red (:data:`HIGH_RGBA`); above ``f_safe``
    it is magenta (:data:`OVER_RGBA`), a force violation.

    Examples:
        >>> force_colors(np.array([0.0, 2.0, 15.0, 20.0]), 2.0, 15.0)[:, :3].round(2)
        array([[0.35, 0.45, 0.65],
               [1.  , 0.85, 0.  ],
               [0.9 , 0.05, 0.05],
               [0.85, 0.  , 0.85]])
    """
    f = np.asarray(forces, dtype=np.float64).reshape(-1)
    if not f_safe > f_min:
        raise ValueError(f"need f_safe > f_min, got {f_safe} and {f_min}")
    t = np.clip((f - f_min) / (f_safe - f_min), 0.0, 1.0)[:, None]
    out = (1 - t) * np.array(LOW_RGBA) + t * np.array(HIGH_RGBA)
    out[f < f_min] = IDLE_RGBA
    out[f > f_safe] = OVER_RGBA
    return out


class ThirdPersonView:
    """Renders an :class:`~tactic.envs.arm.ArmEnv`'s current state as RGB (H, W, 3) uint8.

    Args:
        env: an arm environment (its ``model``, ``data``, ``ix``, ``skin`` and ``cfg`` are
            read; nothing in it is changed except the pads' colours while a frame renders).
        cfg: camera and image size.

    Examples:
        >>> from tactic.envs import make
        >>> env = make("maze", seed=0, images=False)
        >>> _ = env.reset()
        >>> view = ThirdPersonView(env, ViewConfig(width=160, height=90))
        >>> view.render(env.skin.read(env.model, env.data)).shape
        (90, 160, 3)
        >>> view.close()
    """

    def __init__(self, env, cfg: ViewConfig | None = None) -> None:
        ensure_gl_backend()
        cfg = cfg or ViewConfig()
        self.env, self.cfg = env, cfg
        model = env.model
        # the off-screen buffer is sized from the model; a larger view needs a larger one
        g = model.vis.global_
        g.offwidth, g.offheight = max(g.offwidth, cfg.width), max(g.offheight, cfg.height)
        self._renderer = mujoco.Renderer(model, height=cfg.height, width=cfg.width)
        _register_for_exit(self._renderer)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = cfg.lookat
        self.camera.distance, self.camera.azimuth = cfg.distance, cfg.azimuth
        self.camera.elevation = cfg.elevation
        self._opt = mujoco.MjvOption()
        self._opt.sitegroup[3] = 1  # the taxel pads (hidden from the observation camera)
        self._opt.sitegroup[4] = 0  # the task's own goal site: the goal is drawn below
        for grp in overdrawn_groups(model, self._opt):  # drawn over by identical geoms anyway
            self._opt.geomgroup[grp] = 0
        self._pads = np.asarray(env.ix.taxel_sites)
        if (self._pads < 0).any():
            raise ValueError("the view draws the pads: build the env with taxel sites")

    def render(self, forces: np.ndarray | None = None) -> np.ndarray:
        """The current state, pads coloured by ``forces`` (n_taxels,) N (None: all idle)."""
        env, m, d = self.env, self.env.model, self.env.data
        n = len(self._pads)
        f = np.zeros(n) if forces is None else np.asarray(forces, dtype=np.float64)
        saved = m.site_rgba[self._pads].copy()
        m.site_rgba[self._pads] = force_colors(f, env.cfg.f_min, env.cfg.f_safe)
        try:
            r = self._renderer
            r.update_scene(d, camera=self.camera, scene_option=self._opt)
            scene = r.scene
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            self._draw_unsensed(scene)
            self._draw_goal(scene)
            return r.render().copy()
        finally:
            m.site_rgba[self._pads] = saved

    def _draw_unsensed(self, scene: mujoco.MjvScene) -> None:
        """An orange sphere at each arm-vs-world contact that no pad covers."""
        env = self.env
        pos, force, pad = env.skin.contacts(env.model, env.data)
        for p, fn in zip(pos[pad < 0], force[pad < 0], strict=True):
            r = self.cfg.contact_radius * (1.0 + min(fn / env.cfg.f_safe, 2.0))
            _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [r, r, r], p, np.eye(3), UNSENSED_RGBA)

    def _draw_goal(self, scene: mujoco.MjvScene) -> None:
        """The goal position (a sphere of the success radius) and its orientation's axes."""
        entries = dict(self.env.goal_entries())
        if keys.GOAL_WIPE_POINTS in entries:  # a path to wipe: pending points white, done green
            done = np.asarray(entries.get(keys.GOAL_WIPE_DONE, ()), dtype=bool)
            for k, p in enumerate(np.asarray(entries[keys.GOAL_WIPE_POINTS], dtype=np.float64)):
                rgba = WIPED_RGBA if k < len(done) and done[k] else WIPE_RGBA
                r = self.cfg.wipe_radius
                _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [r, r, r], p, np.eye(3), rgba)
        marker = self.env.goal_marker()
        if marker is None:
            return
        p, r = marker
        goal = dict(self.env.goal_entries())
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [r, r, r], p, np.eye(3), GOAL_RGBA)
        if keys.GOAL_QUAT not in goal:
            return
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(goal[keys.GOAL_QUAT], dtype=np.float64))
        R = R.reshape(3, 3)
        L = self.cfg.axis_length
        for k, rgba in enumerate(((0.9, 0.1, 0.1, 1), (0.1, 0.8, 0.1, 1), (0.1, 0.3, 0.95, 1))):
            to = p + L * R[:, k]
            _add_connector(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.004, p, to, rgba)

    def close(self) -> None:
        self._renderer.close()


def _add_geom(scene, kind, size, pos, mat, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return  # a full scene: drop the marker rather than fail the episode
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        kind,
        np.asarray(size, dtype=np.float64),
        np.asarray(pos, dtype=np.float64),
        np.asarray(mat, dtype=np.float64).reshape(-1),
        np.asarray(rgba, dtype=np.float32),
    )
    scene.ngeom += 1


def _add_connector(scene, kind, width, a, b, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).reshape(-1),
                        np.asarray(rgba, dtype=np.float32))  # fmt: skip
    mujoco.mjv_connector(g, kind, width, np.asarray(a, np.float64), np.asarray(b, np.float64))
    scene.ngeom += 1


__all__ = ["ThirdPersonView", "ViewConfig", "force_colors"]
