"""The robot bridge and the 40 Hz loop: MuJoCo robot, a cheap controller, deadline misses,
`tactic run`; the optional Kortex, ROS 2 and Dynamixel parts fail with what to install."""

import json
import time

import numpy as np
import pytest

from tactic import keys
from tactic.hardware.loop import run_loop
from tactic.hardware.robot import MujocoRobot, RobotInterface, velocity_toward
from tactic.planners.controller import make_controller


def test_mujoco_robot_follows_velocity_commands(maze_v0):
    bot = MujocoRobot(maze_v0, seed=1)
    assert isinstance(bot, RobotInterface)
    q0, _ = bot.read()
    u = np.array([0.2, 0, 0, 0, 0, 0, -0.2])
    for _ in range(8):
        bot.send_velocity(u)
    q1, qd1 = bot.read()
    # the impedance loop tracks the commanded velocity: ~0.2 rad/s x 0.2 s
    assert 0.025 < q1[0] - q0[0] < 0.045 and 0.025 < q0[6] - q1[6] < 0.045
    np.testing.assert_allclose(qd1[[0, 6]], [0.2, -0.2], atol=0.05)
    bot.estop()
    q2, _ = bot.read()
    bot.send_velocity(np.ones(7))  # refused after the e-stop
    assert np.abs(bot.read()[0] - q2).max() < 0.01


def test_run_loop_joint_p_reports_the_breakdown(maze_v0):
    bot = MujocoRobot(maze_v0, seed=0)
    ctrl = make_controller("joint-p", task=maze_v0.task)
    d0 = float(bot.observe().get(keys.GOAL_DIST))
    rep = run_loop(bot, ctrl, steps=12)
    s = rep.summary()
    assert s["steps"] == 12 and len(rep.sense_ms) == len(rep.plan_ms) == len(rep.act_ms) == 12
    assert s["phases_ms"]["total"]["p50"] > 0 and 0 <= s["deadline_misses"] <= 12
    assert float(bot.observe().get(keys.GOAL_DIST)) < d0  # it moved toward the goal


class _Slow:
    """A controller that takes longer than the 25 ms period (and one that fails)."""

    needs_goal_observation = False

    def __init__(self, sleep_s, fail_at=None):
        self.sleep_s, self.fail_at, self.calls = sleep_s, fail_at, 0

    def reset(self, goal_observation=None):
        pass

    def __call__(self, td):
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("planner failed")
        time.sleep(self.sleep_s)
        td.set(keys.ACTION, td.get(keys.Q) * 0)
        return td


def test_deadline_misses_are_counted_and_a_failure_estops(maze_v0):
    bot = MujocoRobot(maze_v0, seed=0)
    rep = run_loop(bot, _Slow(0.03), steps=3, realtime=True)
    assert rep.misses == 3 and min(rep.plan_ms) >= 30
    rep = run_loop(bot, _Slow(0.0), steps=3, realtime=True)
    # a fast step misses only when the (shared) machine stalls it: the count is the steps over
    totals = np.add(np.add(rep.sense_ms, rep.plan_ms), rep.act_ms)
    assert rep.misses == int((totals > rep.period_ms).sum())
    with pytest.raises(RuntimeError, match="planner failed"):
        run_loop(bot, _Slow(0.0, fail_at=2), steps=5)
    assert bot.estopped


def test_tactic_run_cli(tmp_path, capsys):
    from tactic.cli import main

    out = tmp_path / "t.json"
    assert (
        main(
            [
                "run",
                "--robot",
                "mujoco",
                "--task",
                "maze-v0",
                "--controller",
                "joint-p",
                "--steps",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rec = json.loads(out.read_text())
    assert rec["steps"] == 4 and set(rec["phases_ms"]) == {"sense", "plan", "act", "total"}
    assert json.loads(capsys.readouterr().out)["controller"] == "joint-p"
    with pytest.raises(SystemExit, match="goal-q"):
        main(["run", "--robot", "kinova", "--controller", "joint-p"])


def test_velocity_toward_keeps_the_direction():
    u = velocity_toward(np.zeros(3), np.array([1.0, -2.0, 0.0]), 4.0, np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(u, [0.5, -1.0, 0.0])


def test_optional_parts_say_what_to_install():
    import importlib.util

    from tactic.hardware.exo import DynamixelExoskeleton, ExoConfig
    from tactic.hardware.robot import KinovaRobot
    from tactic.hardware.ros2 import SkinRos2Bridge, ros2_available

    if importlib.util.find_spec("kortex_api") is None:
        with pytest.raises(ImportError, match="kortex_api.*docs/hardware.md"):
            KinovaRobot()
    if not ros2_available():
        with pytest.raises(ImportError, match="rclpy"):
            SkinRos2Bridge(None)
    # dynamixel-sdk is installed: a port that does not exist is a ConnectionError
    with pytest.raises(ConnectionError, match="cannot open"):
        DynamixelExoskeleton(ExoConfig(port="/dev/tactic-no-such-port"))
