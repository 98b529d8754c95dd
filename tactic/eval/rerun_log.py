"""Episodes as rerun recordings (``tactic eval --rerun out.rrd``; optional extra ``tactic[viz]``).

:class:`RerunLogger` is a per-step callback of :func:`tactic.eval.runner.run_episode`. On the
``step`` timeline (one tick per control step, also ``time`` in s) it logs, under a prefix
(the controller's label):

==============================  ============================================================
entity                          what
==============================  ============================================================
``arm/links``                   link origins (Points3D) in the base frame, m
``arm/skeleton``                the chain of link origins (LineStrips3D)
``arm/frames/<link>``           each link's frame (Transform3D + axes)
``skin/taxels``                 taxel centres coloured by force (blue 0 N -> red F_safe)
``skin/contact_normals``        outward normals of taxels above f_min, length 1 cm per N
``action/<joint>``              the executed joint-velocity command, rad/s (Scalars)
``tactile/max_force``           the largest taxel force, N (Scalars)
``camera/rgb|depth|mask|seg``   the controller's camera: RGB, depth (m), proximity mask M_t,
                                segmentation (when the env renders images)
``plan/best_ee``, ``plan/mean_ee``  the planner's best and mean action sequences (the
                                warm start for the next step), integrated from ``q_{t+1}``
                                and mapped to end-effector paths by forward kinematics
``goal/ee``                     the goal end-effector position (static)
==============================  ============================================================

rerun-sdk is imported lazily; without it the logger fails with what to install.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from tactic import keys


def _rerun():
    try:
        import rerun as rr
    except ImportError as e:  # also: its pyarrow needs another numpy
        raise ImportError(f"rerun logging needs rerun-sdk ({e}); pip install 'tactic[viz]'") from e
    return rr


def force_colors(forces: np.ndarray, f_safe: float) -> np.ndarray:
    """(K,) N -> (K, 3) uint8: blue at 0 N through purple to red at (and above) F_safe.

    Examples:
        >>> force_colors(np.array([0.0, 15.0, 30.0]), 15.0).tolist()
        [[40, 90, 220], [230, 30, 30], [230, 30, 30]]
    """
    s = np.clip(np.asarray(forces, dtype=np.float64) / f_safe, 0.0, 1.0)[:, None]
    lo, hi = np.array([40.0, 90.0, 220.0]), np.array([230.0, 30.0, 30.0])
    return np.rint(lo + s * (hi - lo)).astype(np.uint8)


class RerunLogger:
    """Writes one or more episodes to an ``.rrd`` file, a step at a time.

    Args:
        path: the ``.rrd`` file (created; parent directories too).
        robot: the :class:`~tactic.robots.Robot` whose kinematics place links and taxels.
        f_safe: N, force of the reddest taxel colour; f_min: N, contact threshold of the
            normals; dt: s, the control period (``time`` timeline and the plan integration).
        application_id: rerun's application name.

    Examples:
        >>> logger = RerunLogger("out.rrd", robot, 15.0, 2.0, 0.025)  # doctest: +SKIP
        >>> run_episode(env, ctrl, seed, on_step=logger.episode("tactic-k"))  # doctest: +SKIP
        >>> logger.close()  # doctest: +SKIP
    """

    def __init__(
        self,
        path: str | Path,
        robot,
        f_safe: float,
        f_min: float,
        dt: float,
        application_id: str = "tactic",
    ) -> None:
        rr = _rerun()
        self.rr, self.robot = rr, robot
        self.f_safe, self.f_min, self.dt = f_safe, f_min, dt
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(self.path))

    def episode(self, prefix: str) -> Any:
        """The ``on_step`` callback of :func:`~tactic.eval.runner.run_episode` for one episode,
        logged under ``prefix``."""
        prefix = prefix.strip("/")

        def on_step(step: int, td: TensorDictBase, controller: Any = None) -> None:
            self.log_step(prefix, step, td, controller)

        return on_step

    @torch.no_grad()
    def log_step(self, prefix: str, step: int, td: TensorDictBase, controller: Any = None) -> None:
        """Log observation ``o_t`` with its executed action ``a_t`` (``td``) at ``step``.

        Args:
            prefix: entity path prefix (e.g. the controller label).
            step: the control step t.
            td: the observation TensorDict with ``keys.ACTION`` set (as after the controller).
            controller: the controller that chose the action; its planner's best / mean
                sequences are drawn when it has an ``mppi`` with ``best`` and ``mu``.
        """
        rr, rec, robot = self.rr, self.rec, self.robot
        p = f"/{prefix}" if prefix else ""
        rec.set_time("step", sequence=step)
        rec.set_time("time", duration=step * self.dt)
        q = td.get(keys.Q).detach().to(robot.q_min)
        R, o = (x.cpu().numpy() for x in robot.link_frames(q))  # (n, 3, 3), (n, 3)
        rec.log(f"{p}/arm/links", rr.Points3D(o, radii=0.02))
        rec.log(f"{p}/arm/skeleton", rr.LineStrips3D([np.vstack([np.zeros(3), o])]))
        for name, Ri, oi in zip(robot.link_names, R, o, strict=True):
            rec.log(f"{p}/arm/frames/{name}", rr.Transform3D(translation=oi, mat3x3=Ri),
                    rr.TransformAxes3D(0.08))  # fmt: skip
        force = td.get(keys.TACTILE).detach().cpu().numpy().astype(np.float64)
        pos, nrm = (x.cpu().numpy() for x in robot.taxel_poses(q))  # (N_s, 3) each
        rec.log(f"{p}/skin/taxels",
                rr.Points3D(pos, colors=force_colors(force, self.f_safe), radii=0.012))  # fmt: skip
        on = force > self.f_min
        rec.log(f"{p}/skin/contact_normals",
                rr.Arrows3D(origins=pos[on], vectors=nrm[on] * (0.01 * force[on, None]),
                            colors=force_colors(force[on], self.f_safe)))  # fmt: skip
        rec.log(f"{p}/tactile/max_force", rr.Scalars(float(force.max()) if force.size else 0.0))
        if keys.ACTION in td.keys():
            a = td.get(keys.ACTION).detach().cpu().numpy()
            for j, v in enumerate(a):
                rec.log(f"{p}/action/{_joint(robot, j)}", rr.Scalars(float(v)))
        self._images(p, td)
        if step == 0 and keys.GOAL_POS in td.keys(True):
            goal = td.get(keys.GOAL_POS).detach().cpu().numpy().reshape(1, 3)
            rec.log(f"{p}/goal/ee", rr.Points3D(goal, radii=0.03, colors=[[40, 200, 80]]),
                    static=True)  # fmt: skip
        self._plan(p, q, td, controller)

    def _images(self, p: str, td: TensorDictBase) -> None:
        rr, rec = self.rr, self.rec
        have = td.keys(True)
        if keys.RGB in have:
            rec.log(f"{p}/camera/rgb", rr.Image(td.get(keys.RGB).cpu().numpy()))
        if keys.DEPTH in have:
            rec.log(f"{p}/camera/depth",
                    rr.DepthImage(td.get(keys.DEPTH).cpu().numpy(), meter=1.0))  # fmt: skip
        if keys.PROXIMITY in have:
            m = np.rint(td.get(keys.PROXIMITY).cpu().numpy() * 255).astype(np.uint8)
            rec.log(f"{p}/camera/mask", rr.Image(m, color_model="L"))
        if keys.SEGMENTATION in have:
            seg = td.get(keys.SEGMENTATION).cpu().numpy().astype(np.uint8)
            rec.log(f"{p}/camera/seg", rr.SegmentationImage(seg))

    def _plan(self, p: str, q: torch.Tensor, td: TensorDictBase, controller: Any) -> None:
        mppi = getattr(controller, "mppi", None)
        if mppi is None or getattr(mppi, "best", None) is None:
            return
        a = td.get(keys.ACTION).detach().to(q)
        q1 = q + a * self.dt  # q_{t+1} as the command would move the arm
        paths = {}
        for name, u in (("best_ee", mppi.best), ("mean_ee", mppi.mu)):
            seq = q1 + torch.cumsum(u.detach().to(q), 0) * self.dt  # (H, n) rad
            ee, _ = self.robot.ee_pose(torch.cat([q1[None], seq]))  # (H + 1, 3) m
            paths[name] = ee.cpu().numpy()
        self.rec.log(
            f"{p}/plan/best_ee", self.rr.LineStrips3D([paths["best_ee"]], colors=[[250, 160, 20]])
        )
        self.rec.log(
            f"{p}/plan/mean_ee", self.rr.LineStrips3D([paths["mean_ee"]], colors=[[120, 120, 120]])
        )

    def close(self) -> None:
        """Flush everything to the file."""
        self.rec.flush()
        self.rec.disconnect()


def _joint(robot, j: int) -> str:
    names = getattr(robot, "joint_names", None)
    return str(names[j]) if names is not None and j < len(names) else f"joint_{j}"
