"""RRT-Connect on a toy 2D world (independent validity oracle) and on the real Maze."""

import numpy as np
import pytest

from tactic.data.rrt import CollisionChecker, RRTConfig, densify, plan, rrt_connect


class WallWithGap:
    """2D points; a wall at |x| < 0.1 with a gap at 0.4 < y < 0.6 (or no gap)."""

    def __init__(self, gap: bool = True, max_iters: int = 3000) -> None:
        self.cfg = RRTConfig(step=0.2, edge_res=0.01, max_iters=max_iters, shortcut_iters=50)
        self.gap = gap
        self.checks = 0

    def valid(self, q) -> bool:
        self.checks += 1
        x, y = q
        in_wall = abs(x) < 0.1 and not (self.gap and 0.4 < y < 0.6)
        return not in_wall

    segment_valid = CollisionChecker.segment_valid


def test_rrt_connect_finds_a_valid_path_through_the_gap():
    world = WallWithGap()
    lo, hi = np.array([-1.5, -1.5]), np.array([1.5, 1.5])
    res = rrt_connect(world, [-1.0, 0.0], [1.0, 0.0], lo, hi, np.random.default_rng(0))
    assert res.success and res.start_valid and res.goal_valid
    np.testing.assert_allclose(res.path[0], [-1, 0])
    np.testing.assert_allclose(res.path[-1], [1, 0])
    # independent check: every point along the path, finely interpolated, is outside the wall
    fine = densify(res.path, 0.002)
    x, y = fine[:, 0], fine[:, 1]
    assert not np.any((np.abs(x) < 0.1) & ~((y > 0.4) & (y < 0.6)))
    assert np.any(np.abs(x) < 0.1)  # it crosses the wall line, through the gap


def test_rrt_connect_reports_failure_within_its_budget():
    world = WallWithGap(gap=False, max_iters=200)
    lo, hi = np.array([-1.5, -1.5]), np.array([1.5, 1.5])
    res = rrt_connect(world, [-1.0, 0.0], [1.0, 0.0], lo, hi, np.random.default_rng(0))
    assert not res.success and res.path is None and res.iters == 200


def test_densify_spacing():
    path = np.array([[0.0, 0.0], [1.0, 0.5], [1.0, 0.5], [0.0, 0.0]])
    d = densify(path, 0.1)
    assert np.abs(np.diff(d, axis=0)).max() <= 0.1 + 1e-12
    np.testing.assert_allclose(d[0], path[0])
    np.testing.assert_allclose(d[-1], path[-1])


def test_unknown_mode_lists_known():
    with pytest.raises(ValueError, match="free"):
        RRTConfig(mode="bogus")


@pytest.fixture(scope="module")
def maze():
    from tactic.envs import make

    env = make("maze", seed=0, images=False)
    env.set_seed(4)
    env.reset()
    yield env
    env.close()


def test_validity_modes_agree_with_mujoco_contacts(maze):
    """Free mode rejects what MuJoCo's own contact list (on the env's data) calls contact."""
    free = CollisionChecker(maze, RRTConfig(mode="free"))
    contact = CollisionChecker(maze, RRTConfig(mode="contact"))
    q_goal = maze.layout["q_goal"]
    maze.set_arm(q_goal)  # the env's own model and data, poles upright at reset
    pens = [pen for _, pen, _ in maze.robot_pole_penetrations()]
    assert pens and max(pens) <= maze.cfg.goal_clearance + 1e-6
    assert not free.valid(q_goal)  # the Maze goal touches poles by construction
    assert contact.valid(q_goal)  # shallow contact, within the force bound
    # far from every pole, above the floor: valid in both modes
    q_up = np.array([0.0, -0.5, 3.14, -1.5, 0.0, -0.5, 1.57])
    maze.set_arm(q_up)
    assert not maze.robot_pole_penetrations()
    assert free.valid(q_up) and contact.valid(q_up)


def test_plan_on_the_maze_reaches_the_goal_pose(maze):
    res = plan(maze, RRTConfig(mode="contact"), seed=4)
    assert res.success
    np.testing.assert_allclose(res.path[0], maze.layout["q_start"])
    checker = CollisionChecker(maze, RRTConfig(mode="contact"))
    start = 1 if res.start_repaired else 0  # leaving an initial overlap is not checked
    for a, b in zip(res.path[start:-1], res.path[start + 1 :], strict=True):
        assert checker.segment_valid(a, b)
    # the last configuration reaches the target, checked with MuJoCo's kinematics
    maze.set_arm(res.path[-1])
    p, _ = maze.ee_pose()
    assert np.linalg.norm(p - maze.goal_pos) <= RRTConfig().goal_pos_tol + 1e-9
