"""The real-time control loop of ``tactic run``: sense -> plan -> act at the control rate.

Each step is timed in three phases (the latency breakdown of the paper's Appendix "System
Overview and Latency Breakdown", at the granularity this loop sees):

- ``sense``: the robot's observation (joint feedback, forward kinematics, the skin frame);
- ``plan``: the controller's call, which writes ``"action"``;
- ``act``: sending the joint-velocity command (on the MuJoCo robot this includes the
  simulated control period: 25 physics steps of the 1 kHz impedance law).

A step whose three phases together exceed the period (25 ms at 40 Hz) is a deadline miss;
the loop then starts the next step at once (no catch-up bursts). With ``realtime`` the loop
sleeps to the next tick, as it must on hardware; without it, the simulated robot runs as
fast as it steps and the misses still count the budget.

Examples:
    >>> from tactic.envs import make
    >>> from tactic.hardware.robot import MujocoRobot
    >>> from tactic.planners.controller import make_controller
    >>> env = make("maze-v0", seed=0, images=False)
    >>> bot = MujocoRobot(env)
    >>> ctrl = make_controller("joint-p", task=env.task)
    >>> rep = run_loop(bot, ctrl, steps=3)
    >>> rep.steps, sorted(rep.summary()["phases_ms"])
    (3, ['act', 'plan', 'sense', 'total'])
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from tactic import keys

log = logging.getLogger(__name__)

PHASES = ("sense", "plan", "act")


@dataclass
class LoopReport:
    """Per-step timings (ms) and the deadline misses of one run."""

    period_ms: float
    sense_ms: list = field(default_factory=list)
    plan_ms: list = field(default_factory=list)
    act_ms: list = field(default_factory=list)
    misses: int = 0
    steps: int = 0
    stopped: str = ""  # why the loop ended early ("" when it ran all its steps)

    def summary(self) -> dict:
        """p50 / p90 / p99 / max per phase and of the total, ms; misses and their share."""
        total = np.add.reduce([np.asarray(getattr(self, f"{p}_ms")) for p in PHASES])
        out = {}
        for name, x in (
            *((p, np.asarray(getattr(self, f"{p}_ms"))) for p in PHASES),
            ("total", np.asarray(total)),
        ):
            out[name] = (
                (
                    {
                        k: float(np.percentile(x, q))
                        for k, q in (("p50", 50), ("p90", 90), ("p99", 99))
                    }
                    | {"max": float(x.max())}
                )
                if x.size
                else {}
            )
        return {
            "steps": self.steps,
            "period_ms": self.period_ms,
            "deadline_misses": self.misses,
            "miss_fraction": self.misses / self.steps if self.steps else 0.0,
            "phases_ms": out,
            "stopped": self.stopped,
        }


def run_loop(
    robot,
    controller,
    steps: int,
    realtime: bool = False,
    skin=None,
    stop_on_skin_fault: bool = True,
    log_every: int = 0,
) -> LoopReport:
    """Run ``controller`` on ``robot`` (a :class:`~tactic.hardware.robot.RobotInterface`)
    for ``steps`` control steps.

    Args:
        robot: the arm; its ``control_dt`` is the period.
        controller: a :class:`~tactic.planners.interfaces.Controller` (reset here with the
            robot's goal observation when it needs one).
        steps: control steps.
        realtime: sleep to each tick (hardware); False runs a simulation flat out.
        skin: a :class:`~tactic.hardware.SkinDriver`; with ``stop_on_skin_fault`` a frame
            with a disconnected board or an inactive channel e-stops the robot.
        log_every: log one step's breakdown every this many steps (0: only the summary).

    Returns:
        The :class:`LoopReport`. The robot is e-stopped if the controller raises (the error
        is re-raised) and commanded zero velocity at the end.
    """
    period = robot.control_dt
    rep = LoopReport(period_ms=period * 1e3)
    goal = None
    if getattr(controller, "needs_goal_observation", False):
        if not hasattr(robot, "goal_observation"):
            raise ValueError(
                f"controller {type(controller).__name__} needs a goal observation, "
                f"which {type(robot).__name__} cannot render"
            )
        goal = robot.goal_observation()
    controller.reset(goal_observation=goal)
    t_next = time.perf_counter()
    try:
        for i in range(steps):
            t0 = time.perf_counter()
            td = robot.observe()
            if skin is not None and stop_on_skin_fault:
                frame = skin.latest()
                if frame is not None and not frame.status.valid.all():
                    bad = [str(f) for f in frame.status.faults][:3]
                    robot.estop()
                    rep.stopped = "skin fault: " + "; ".join(bad)
                    log.error("e-stop: %s", rep.stopped)
                    break
            t1 = time.perf_counter()
            controller(td)
            t2 = time.perf_counter()
            robot.send_velocity(td.get(keys.ACTION).detach().cpu().double().numpy())
            t3 = time.perf_counter()
            rep.sense_ms.append((t1 - t0) * 1e3)
            rep.plan_ms.append((t2 - t1) * 1e3)
            rep.act_ms.append((t3 - t2) * 1e3)
            rep.steps += 1
            if t3 - t0 > period:
                rep.misses += 1
            if log_every and i % log_every == 0:
                log.info(
                    "step %d: sense %.2f ms, plan %.2f ms, act %.2f ms, misses %d",
                    i,
                    rep.sense_ms[-1],
                    rep.plan_ms[-1],
                    rep.act_ms[-1],
                    rep.misses,
                )
            if getattr(robot, "done", False):
                rep.stopped = "episode done"
                break
            t_next += period
            if realtime:
                delay = t_next - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                else:
                    t_next = time.perf_counter()  # late: start the next step now
    except BaseException:
        robot.estop()
        raise
    if not getattr(robot, "estopped", False):
        robot.send_velocity(np.zeros(robot.n_dof))
    return rep


__all__ = ["LoopReport", "PHASES", "run_loop"]
