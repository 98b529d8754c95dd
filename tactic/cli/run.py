"""``tactic run``: a controller on a robot at the control rate, with the latency breakdown.

tactic run --robot mujoco --task maze-v0 --controller joint-p --steps 200
tactic run --robot mujoco --controller tactic-k --steps 40 --out runs/run_timing.json
tactic run --robot kinova --ip 192.168.1.10 --controller tactic-k --goal-q 0 0.3 3.14 -2 0 -0.8 1.57
           --skin-port 9870 --calibration calib.json

Every step is timed as sense / plan / act; a step longer than the period (25 ms at 40 Hz)
is a deadline miss. The JSON summary (p50/p90/p99 per phase, misses) goes to stdout and
``--out``. On the Kinova the loop runs in real time, e-stops on an exception or a skin fault
(a disconnected board or an inactive channel), and needs Kinova's ``kortex_api``
(docs/hardware.md).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from tactic.cli.options import (
    VerbParser,
    add_checkpoint_options,
    checkpoint_dir,
    checkpoint_kwargs,
    positive_int,
)

log = logging.getLogger(__name__)


def _parser() -> VerbParser:
    p = VerbParser(prog="tactic run", description=__doc__)
    p.add_argument("--robot", choices=("mujoco", "kinova"), default="mujoco")
    p.add_argument("--controller", default="tactic-k", help="registered controller")
    p.add_argument("--task", default="maze-v0", help="task (mujoco) or the task spec (kinova)")
    p.add_argument("--steps", type=positive_int, default=200, help="control steps")
    p.add_argument("--seed", type=int, default=0, help="episode seed (mujoco)")
    p.add_argument("--realtime", action="store_true", help="hold 40 Hz (always on for kinova)")
    p.add_argument("--log-every", type=int, default=40, help="steps between breakdown logs")
    p.add_argument("--out", default=None, help="also write the JSON summary here")
    k = p.add_argument_group("kinova")
    k.add_argument("--ip", default="192.168.1.10")
    k.add_argument("--username", default="admin")
    k.add_argument(
        "--password",
        default=os.environ.get("KINOVA_PASSWORD", "admin"),
        help="(default: $KINOVA_PASSWORD, else the factory 'admin')",
    )
    k.add_argument("--goal-q", type=float, nargs="+", default=None, help="goal joints, rad")
    k.add_argument("--skin-port", type=int, default=None, help="start the skin driver here")
    k.add_argument("--calibration", default=None, help="skin calibration JSON")
    add_checkpoint_options(p)
    return p


def _controller(name: str, task, ns):
    from tactic.planners.controller import CONTROLLERS, make_controller

    if name not in CONTROLLERS:
        raise SystemExit(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS.names())}")
    ckpt = checkpoint_kwargs(ns)
    accepted = CONTROLLERS.entry(name).accepted()
    if accepted is not None:
        ckpt = {k: v for k, v in ckpt.items() if k in accepted}
    return make_controller(name, task=task, **ckpt)


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    ns = _parser().parse_args(argv)
    from tactic.hardware.loop import run_loop
    from tactic.planners.controller import CONTROLLERS

    skin = None
    with checkpoint_dir(ns.checkpoints):
        if ns.robot == "mujoco":
            from tactic.envs import ENVS, make
            from tactic.hardware.robot import MujocoRobot

            if ns.task not in ENVS:
                raise SystemExit(f"unknown task {ns.task!r}; known: {', '.join(ENVS.names())}")
            if ns.controller not in CONTROLLERS:
                raise SystemExit(
                    f"unknown controller {ns.controller!r}; known: {', '.join(CONTROLLERS.names())}"
                )
            images = CONTROLLERS.entry(ns.controller).meta.get("uses_images", False)
            env = make(ns.task, seed=ns.seed, images=images)
            robot = MujocoRobot(env, seed=ns.seed)
            ctrl = _controller(ns.controller, env.task, ns)
            realtime = ns.realtime
        else:
            from dataclasses import replace

            import numpy as np

            from tactic.envs import make
            from tactic.hardware.robot import KinovaRobot
            from tactic.hardware.transport import goal_from_q

            if ns.goal_q is None:
                raise SystemExit("--robot kinova needs --goal-q (7 joint angles, rad)")
            # the task's limits (F_safe, f_min, rate) from its spec, on the hardware skin
            spec = make(ns.task, seed=0, images=False)
            task = replace(spec.task, skin="kinova-22", n_taxels=22)
            spec.close()
            if ns.skin_port is not None:
                from tactic.hardware.calibration import load_calibration
                from tactic.hardware.driver import DriverConfig, SkinDriver

                skin = SkinDriver(
                    DriverConfig(port=ns.skin_port), calibration=load_calibration(ns.calibration)
                ).start()
                skin.tare()
            from tactic.robots import load_robot

            model = load_robot("kinova3", skin="kinova-22")
            goal = goal_from_q(model, np.asarray(ns.goal_q, dtype=np.float64))
            robot = KinovaRobot(
                ns.ip,
                username=ns.username,
                password=ns.password,
                robot=model,
                skin=skin,
                goal=goal,
                f_safe=task.f_safe,
            )
            ctrl = _controller(ns.controller, task, ns)
            realtime = True
        try:
            rep = run_loop(
                robot, ctrl, ns.steps, realtime=realtime, skin=skin, log_every=ns.log_every
            )
        finally:
            robot.close()
            if skin is not None:
                skin.stop()
    out = {"robot": ns.robot, "controller": ns.controller, "task": ns.task, **rep.summary()}
    text = json.dumps(out, indent=1)
    if ns.out:
        Path(ns.out).parent.mkdir(parents=True, exist_ok=True)
        Path(ns.out).write_text(text + "\n")
    print(text)
    return 0
