"""Episode videos a person can follow: the scene from outside beside what the controller sees.

Each frame (:func:`compose_frame`) holds

- the third-person view (:class:`~tactic.envs.view.ThirdPersonView`: the whole scene, the
  pads coloured by force, contacts on uncovered links, the goal) with a colour key;
- the controller's own camera image and its proximity mask M_t, in a column to its right
  (rendered for the video when the controller plans without images);
- a strip below: the largest pad force, the force on uncovered links and F_safe over time,
  and the end-effector's distance to the goal, drawn up to the current step.

:class:`EpisodeVideo` streams the frames into an mp4 as the episode runs (a 60 s episode at
480p would not fit in memory) and writes the frame with the largest pad force as a png
still. Both files appear atomically. Software EGL rendering is slow: on this project's 2-core
CPU the 854 x 480 view took 69-131 ms a frame on a lightly shared machine, and on a heavily
shared one (load 40-60) 1.24 s for the view and 2.95 s for a whole frame against 89 ms for an
image-free environment step. Videos are therefore opt-in (``tactic eval --video``); an
evaluation without them renders nothing extra.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from tensordict import TensorDictBase

from tactic import keys
from tactic.envs.view import (
    GOAL_RGBA,
    HIGH_RGBA,
    OVER_RGBA,
    UNSENSED_RGBA,
    ThirdPersonView,
    ViewConfig,
    force_colors,
)

STRIP_HEIGHT = 150  # px
_WHITE, _GREY, _DARK = (255, 255, 255), (150, 150, 150), (30, 30, 30)


def _cv2():
    import cv2

    return cv2


def _bgr(rgba) -> tuple[int, int, int]:
    """An RGBA in [0, 1] as an OpenCV colour of an RGB canvas (0-255 ints)."""
    return tuple(int(round(255 * c)) for c in rgba[:3])


def mask_image(mask: np.ndarray, size: int) -> np.ndarray:
    """The proximity mask (h, w) in [0, 1] as a (size, size, 3) uint8 RGB picture (magma)."""
    cv2 = _cv2()
    m = np.clip(np.asarray(mask, dtype=np.float32), 0, 1)
    img = cv2.applyColorMap((255 * m).astype(np.uint8), cv2.COLORMAP_MAGMA)[..., ::-1]
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST)


def _label(img, text: str, org, scale: float = 0.5, color=_WHITE) -> None:
    """Text at ``org``; light text gets a dark outline to stay readable over the scene."""
    cv2 = _cv2()
    if sum(color) > 300:
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def _legend(img: np.ndarray, f_min: float, f_safe: float) -> None:
    """Colour key of the pads and markers, bottom left of the third-person view."""
    cv2 = _cv2()
    h = img.shape[0]
    x0, y0, w = 12, h - 58, 150
    ramp = force_colors(np.linspace(f_min, f_safe, w), f_min, f_safe)
    for i, c in enumerate(ramp):
        cv2.line(img, (x0 + i, y0), (x0 + i, y0 + 12), _bgr(c), 1)
    cv2.rectangle(img, (x0 + w + 4, y0), (x0 + w + 16, y0 + 12), _bgr(OVER_RGBA), -1)
    _label(img, f"pad force {f_min:g}-{f_safe:g} N, > F_safe", (x0, y0 - 6), 0.42)
    cv2.circle(img, (x0 + 6, y0 + 30), 6, _bgr(UNSENSED_RGBA), -1)
    _label(img, "contact on an uncovered link", (x0 + 18, y0 + 35), 0.42)
    cv2.circle(img, (x0 + 6, y0 + 48), 6, _bgr((*GOAL_RGBA[:3], 1)), -1)
    _label(img, "goal (success radius)", (x0 + 18, y0 + 53), 0.42)


def _plot(canvas, box, t, series, y_max: float, t_max: float, title: str, hline=None) -> None:
    """Polylines of ``series`` [(values, colour)] against ``t`` inside ``box`` (x, y, w, h)."""
    cv2 = _cv2()
    x, y, w, h = box
    cv2.rectangle(canvas, (x, y), (x + w, y + h), _GREY, 1)
    _label(canvas, title, (x + 6, y + 16), 0.45, _DARK)
    to_px = lambda tt, v: np.stack(  # noqa: E731
        [x + np.asarray(tt) / t_max * w, y + h - np.clip(np.asarray(v) / y_max, 0, 1) * (h - 4)],
        axis=-1,
    ).astype(np.int32)
    if hline is not None:
        value, color, text = hline
        yy = int(to_px([0], [value])[0, 1])
        cv2.line(canvas, (x, yy), (x + w, yy), color, 1, cv2.LINE_AA)
        _label(canvas, text, (x + w - 120, yy - 4), 0.4, color)
    for values, color in series:
        if len(values) > 1:
            cv2.polylines(canvas, [to_px(t, values)], False, color, 2, cv2.LINE_AA)
    _label(canvas, f"{y_max:.3g}", (x + 4, y + 30), 0.38, _DARK)
    _label(canvas, f"{t_max:.0f} s", (x + w - 34, y + h - 4), 0.35, _DARK)


def compose_frame(
    view: np.ndarray,
    camera_rgb: np.ndarray,
    mask: np.ndarray,
    history: dict[str, np.ndarray],
    dt: float,
    t_max: float,
    f_min: float,
    f_safe: float,
    title: str = "",
) -> np.ndarray:
    """One video frame, RGB (H + STRIP_HEIGHT, W + H // 2, 3) uint8, each size rounded up to
    an even number (video codecs need even sizes).

    Args:
        view: third-person image (H, W, 3).
        camera_rgb: the controller's camera image (h, w, 3), scaled to (H // 2) squared.
        mask: the proximity mask (h, w) in [0, 1], scaled the same.
        history: ``max_force`` and ``unsensed`` (T,) N, ``goal_dist`` (T,) m, up to now.
        dt: control period, s; t_max: the time axis' end, s (the episode cap).
        f_min, f_safe: N, the pad colour range and the safe-force line.
        title: written over the view, with the time.
    """
    cv2 = _cv2()
    H, W = view.shape[:2]
    side = H // 2
    even = lambda n: n + n % 2  # noqa: E731
    canvas = np.full((even(H + STRIP_HEIGHT), even(W + side), 3), 245, np.uint8)
    canvas[:H, :W] = view
    cam = cv2.resize(np.ascontiguousarray(camera_rgb), (side, side),
                     interpolation=cv2.INTER_NEAREST)  # fmt: skip
    canvas[:side, W : W + side] = cam
    canvas[side : 2 * side, W : W + side] = mask_image(mask, side)
    T = len(history["goal_dist"])
    _label(canvas, f"{title}   t = {T * dt:5.2f} s".strip(), (12, 24), 0.6)
    _legend(canvas[:H, :W], f_min, f_safe)
    _label(canvas, "controller camera", (W + 8, 20), 0.45)
    _label(canvas, "proximity mask", (W + 8, side + 20), 0.45)
    t = np.arange(T) * dt
    half = (W + side) // 2
    f_top = max(1.5 * f_safe, float(np.max(history["max_force"], initial=0.0)) * 1.1)
    _plot(canvas, (8, H + 6, half - 16, STRIP_HEIGHT - 12), t,
          [(history["max_force"], _bgr(HIGH_RGBA)), (history["unsensed"], _bgr(UNSENSED_RGBA))],
          f_top, t_max, "largest pad force (red), uncovered links (orange), N",
          hline=(f_safe, _bgr(OVER_RGBA), f"F_safe = {f_safe:g} N"))  # fmt: skip
    g_top = max(0.05, float(np.max(history["goal_dist"], initial=0.0)) * 1.1)
    _plot(canvas, (half + 8, H + 6, half - 16, STRIP_HEIGHT - 12), t,
          [(history["goal_dist"], _bgr((0.15, 0.35, 0.85)))], g_top, t_max,
          "end-effector distance to the goal, m")  # fmt: skip
    return canvas


class EpisodeVideo:
    """Streams an episode into ``out`` (mp4) and its strongest-contact frame into a png.

    Call :meth:`add` with each observation (the reset's and every step's), then
    :meth:`close`; :meth:`abort` drops the partial files.

    Args:
        env: the episode's :class:`~tactic.envs.arm.ArmEnv`.
        out: the mp4 path; the still goes next to it with the suffix ``.png``.
        view: the third-person camera (default :class:`~tactic.envs.view.ViewConfig`).
        title: written on every frame (controller, task, seed).
    """

    def __init__(self, env, out: str | Path, view: ViewConfig | None = None, title: str = ""):
        from tactic.envs.camera import Camera
        from tactic.eval.files import temp_path

        self.env, self.out, self.title = env, Path(out), title
        self.view = ThirdPersonView(env, view)
        self._camera = None
        if env.camera is None:  # a blind controller: draw what its camera would show
            c = env.cfg.scene.camera
            self._camera = Camera(env.model, env.ix.camera, c.height, c.width, env.ix.geom_class)
        task = env.task
        self.dt, self.t_max = task.control_dt, task.max_steps * task.control_dt
        self.f_min, self.f_safe = task.f_min, task.f_safe
        self.history: dict[str, list[float]] = {"max_force": [], "unsensed": [], "goal_dist": []}
        self._tmp = temp_path(self.out, keep_suffix=True)
        self._writer = None
        self._still: tuple[float, np.ndarray | None] = (-1.0, None)
        self._last: np.ndarray | None = None

    def add(self, td: TensorDictBase) -> np.ndarray:
        """Render and write the frame of observation ``td``; returns it (RGB)."""
        cv2 = _cv2()
        forces = td.get(keys.TACTILE).cpu().numpy().astype(np.float64)
        if keys.RGB in td.keys(True) and keys.PROXIMITY in td.keys(True):
            rgb, mask = td.get(keys.RGB).cpu().numpy(), td.get(keys.PROXIMITY).cpu().numpy()
        else:
            img = self.env.render_images(forces.astype(np.float32), self._camera)
            rgb, mask = img["rgb"], img["proximity"]
        self.history["max_force"].append(float(forces.max(initial=0.0)))
        self.history["unsensed"].append(float(td.get(keys.UNSENSED_FORCE).reshape(-1)[0]))
        self.history["goal_dist"].append(float(td.get(keys.GOAL_DIST).reshape(-1)[0]))
        hist = {k: np.asarray(v) for k, v in self.history.items()}
        frame = compose_frame(self.view.render(forces), rgb, mask, hist, self.dt, self.t_max,
                              self.f_min, self.f_safe, self.title)  # fmt: skip
        if self._writer is None:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            h, w = frame.shape[:2]
            fps = max(1, round(1.0 / self.dt))
            self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"),
                                           fps, (w, h))  # fmt: skip
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        if hist["max_force"][-1] > self._still[0]:
            self._still = (hist["max_force"][-1], frame)
        self._last = frame
        return frame

    def close(self) -> Path:
        """Finish the mp4 and write the still; returns the mp4's path."""
        from tactic.eval.files import atomic_path

        cv2 = _cv2()
        if self._writer is None:
            raise RuntimeError("no frame was added to the video")
        self._writer.release()
        os.replace(self._tmp, self.out)
        force, still = self._still
        still = still if force > 0 else self._last
        with atomic_path(self.out.with_suffix(".png"), keep_suffix=True) as tmp:
            cv2.imwrite(str(tmp), cv2.cvtColor(still, cv2.COLOR_RGB2BGR))
        self._free()
        return self.out

    def abort(self) -> None:
        """Drop the partial mp4 (after an error or an interruption)."""
        if self._writer is not None:
            self._writer.release()
        self._tmp.unlink(missing_ok=True)
        self._free()

    def _free(self) -> None:
        self.view.close()
        if self._camera is not None:
            self._camera.close()
        self._writer = None


__all__ = ["STRIP_HEIGHT", "EpisodeVideo", "compose_frame", "mask_image"]
