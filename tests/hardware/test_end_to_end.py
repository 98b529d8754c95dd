"""Simulator -> UDP on 127.0.0.1 -> driver threads -> the controller's observation TensorDict."""

import threading
import time

import numpy as np
import torch

from tactic import keys
from tactic.hardware.driver import DriverConfig, SkinDriver
from tactic.hardware.robot import MujocoRobot
from tactic.hardware.simulator import BoardSimulator, ForceTrace, SimConfig
from tactic.hardware.transport import build_observation, goal_from_q


def test_simulator_to_driver_to_observation_over_loopback(maze_v0):
    f = np.zeros((50, 22))
    f[:, 14] = 8.0  # a press on wrist 1
    drv = SkinDriver(DriverConfig(host="127.0.0.1", port=0, host_clock_stamps=True))
    with drv:
        sim = BoardSimulator(ForceTrace(f, 100.0), SimConfig(port=drv.port, rate_hz=800.0))
        stop = threading.Event()
        th = threading.Thread(target=sim.run, kwargs={"stop": stop, "duration_s": 5.0})
        th.start()
        try:
            deadline = time.monotonic() + 4.0
            frame = None
            while time.monotonic() < deadline:  # until the filter has settled on the press
                frame = drv.wait_frame(timeout=1.0)
                if frame.status.ok and abs(frame.forces[14] - 8.0) < 0.2:
                    break
            assert frame is not None and frame.status.ok, [str(x) for x in frame.status.faults]
        finally:
            stop.set()
            th.join()
    assert abs(frame.forces[14] - 8.0) < 0.2 and np.delete(frame.forces, 14).max() < 0.2
    assert drv.recv_latency_us and min(drv.recv_latency_us) >= 0
    assert drv.stats()["bad_packets"] == 0

    # the same entries, dtypes and shapes as the simulated task's observation
    env = maze_v0
    robot = MujocoRobot(env, seed=0)
    sim_td = robot.observe()
    q, qd = robot.read()
    goal = goal_from_q(env.robot, env.goal_q)
    td = build_observation(env.robot, q, qd, frame.forces, goal, f_safe=env.cfg.f_safe)
    spec = env.observation_spec
    for key in (
        keys.TACTILE,
        keys.Q,
        keys.QD,
        keys.EE_POS,
        keys.EE_QUAT,
        keys.GOAL_Q,
        keys.GOAL_POS,
        keys.FORCE_VIOLATION,
        keys.GOAL_DIST,
    ):
        assert td.get(key).dtype == sim_td.get(key).dtype == spec[key].dtype, key
        assert td.get(key).shape == sim_td.get(key).shape == spec[key].shape, key
    assert spec[keys.OBS].is_in(td.get(keys.OBS).select(*spec[keys.OBS].keys()))
    # forward kinematics agree with the simulator's own end-effector pose
    torch.testing.assert_close(td.get(keys.EE_POS), sim_td.get(keys.EE_POS), atol=1e-4, rtol=0)
    qa, qb = td.get(keys.EE_QUAT), sim_td.get(keys.EE_QUAT)
    assert abs(float((qa * qb).sum().abs()) - 1.0) < 1e-4
    torch.testing.assert_close(td.get(keys.GOAL_Q), sim_td.get(keys.GOAL_Q))
    assert td.get(keys.TACTILE)[14] > 7.5
