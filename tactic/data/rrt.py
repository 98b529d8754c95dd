"""RRT-Connect in joint space against MuJoCo collision checking, with bounded contact.

Feasible start/goal pairs for data collection (paper, "Data and Training Protocol") come from
this planner. It checks configurations on a private copy of an arm environment's model and
data (the environment's own simulator state is never touched), with the props where the
task's :meth:`~tactic.envs.arm.ArmEnv.planning_scene` puts them (the Maze: the current
layout's poles standing upright; Reach: the blocks where they stand; Bed Bathing: the bed and
the person at rest).

Two validity modes (:class:`RRTConfig` ``mode``):

- ``"free"``: no contact at all. Any arm-prop, arm-floor or arm-arm (self) penetration makes a
  configuration invalid.
- ``"contact"``: whole-arm contact with the task's compliant props (the Maze's poles, Bed
  Bathing's person) is permitted within a force bound. A Maze pole is hinged at the floor
  with a torsional spring of stiffness ``kappa`` (N m/rad); pushed at height ``h`` by
  ``delta`` metres it exerts about ``F = kappa * delta / h**2`` Newtons; a prop on a linear
  spring of ``k`` N/m (the person's body parts) ``F = k * delta``. A contact is accepted
  while ``F <= f_bound`` and ``delta <= pen_max`` (deeper overlaps would mean the link has
  passed through the prop rather than pushed it). The floor, self-collisions and rigid props
  (Reach's blocks, Bed Bathing's bed and rail) stay forbidden, so on a task without
  compliant props both modes are the same.

The static penetration of an upright pole is only a proxy for the force the compliant pole
exerts when the arm actually bends it, which is why the data collection tracks the resulting
path in closed loop and keeps the force flags of what really happened.

Examples:
    >>> from tactic.envs import make
    >>> env = make("maze", seed=0, images=False)
    >>> _ = env.set_seed(3); _ = env.reset()
    >>> res = plan(env, RRTConfig(mode="contact"), seed=0)
    >>> res.success, res.path.shape[1]
    (True, 7)
"""

from __future__ import annotations

import copy
import logging
import time
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

log = logging.getLogger(__name__)

MODES = ("free", "contact")


@dataclass
class RRTConfig:
    """Budget and validity model of the joint-space RRT-Connect planner."""

    mode: str = "contact"  # "free" (no contact) or "contact" (bounded pole contact)
    max_iters: int = 2000  # planner budget: RRT-Connect iterations (sample + extend + connect)
    step: float = 0.25  # rad, largest extension per iteration (joint-space L2 norm)
    edge_res: float = 0.04  # rad, largest joint change between two checked configurations
    goal_bias: float = 0.1  # probability of sampling the other tree's root
    sample_margin: float = 0.8  # rad, the sampling box around start and goal, per joint
    pen_max: float = 0.02  # m, deepest pole overlap accepted in "contact" mode
    f_bound: float = 15.0  # N, largest estimated pole force in "contact" mode (F_safe)
    h_min: float = 0.05  # m, lowest contact height used in the force estimate
    shortcut_iters: int = 150  # random shortcutting attempts on a found path
    repair_sigmas: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5)  # rad, endpoint repair
    repair_samples: int = 40  # candidates per repair radius
    goal_pos_tol: float = 0.02  # m, a repaired goal stays this close to the target position
    goal_rot_tol: float = 0.15  # rad, and this close to the target orientation

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown RRT mode {self.mode!r}; known modes: {list(MODES)}")


@dataclass
class PlanResult:
    """Outcome of one planning query."""

    success: bool
    path: np.ndarray | None  # (K, n_dof) rad, start to goal, after shortcutting
    iters: int  # RRT-Connect iterations used
    checks: int  # configurations checked for validity
    seconds: float
    start_valid: bool  # the start (as given, or repaired) is valid
    goal_valid: bool  # the goal (as given, or repaired) is valid
    nodes: int = 0  # tree nodes, both trees
    start_repaired: bool = False  # the given start was invalid and a valid neighbour was used
    goal_repaired: bool = False  # the given goal was invalid and a valid neighbour was used
    info: dict = field(default_factory=dict)

    def length(self) -> float:
        """Joint-space path length, rad (nan without a path)."""
        if self.path is None:
            return float("nan")
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum())


class CollisionChecker:
    """Validity of arm configurations on a private copy of an arm env's model and data.

    Args:
        env: a reset :class:`~tactic.envs.arm.ArmEnv` (its props as its ``planning_scene``
            places them; a Maze's poles upright).
        cfg: validity mode and bounds.
    """

    def __init__(self, env, cfg: RRTConfig) -> None:
        self.cfg = cfg
        m = copy.deepcopy(env.model)
        ix = env.ix
        robot_bodies = np.asarray(ix.robot_bodies)
        arm = np.isin(m.geom_bodyid, robot_bodies) & (m.geom_contype != 0)
        # The scene has arm-arm contacts disabled (the real arm's self-collision is handled
        # by the planner's learned classifier); enable them here on a private bit (4). The
        # broadphase filters by body_contype/body_conaffinity, so those are updated too.
        m.geom_contype[arm] |= 4
        m.geom_conaffinity[arm] |= 4
        m.body_contype[robot_bodies] |= 4
        m.body_conaffinity[robot_bodies] |= 4
        self.model, self.data = m, mujoco.MjData(m)
        self.qpos_adr = np.asarray(ix.robot_qpos)
        scene = env.planning_scene()
        self.data.mocap_pos[:] = scene.mocap_pos
        self.data.mocap_quat[:] = scene.mocap_quat
        self._is_robot = np.zeros(m.nbody, bool)
        self._is_robot[robot_bodies] = True
        # "pole": a compliant prop ("contact" mode may push into it within the force bound)
        self._is_pole = np.zeros(m.ngeom, bool)
        self._is_pole[np.asarray(scene.compliant_geoms, dtype=np.int64)] = True
        self.kappa = float(scene.hinge_stiffness)
        # props on a linear spring (F = k delta) are compliant too
        self._is_spring = np.zeros(m.ngeom, bool)
        self._is_spring[np.asarray(scene.spring_geoms, dtype=np.int64)] = True
        self._is_pole |= self._is_spring
        self.k_spring = float(scene.spring_stiffness)
        # arm-arm body pairs overlapping at the zero configuration are part of the model's
        # hull design (e.g. base and shoulder), not self-collisions
        self._self_ok: set[tuple[int, int]] = set()
        for b1, b2, _ in self._contacts(np.zeros(len(self.qpos_adr)), kinds=("self",)):
            self._self_ok.add((b1, b2))
        self.checks = 0

    def _contacts(self, q: np.ndarray, kinds=("pole", "other", "self")):
        """(body1, body2, kind, ...) for each contact at ``q``: kind in pole / other / self."""
        m, d = self.model, self.data
        d.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out = []
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
            r1, r2 = self._is_robot[b1], self._is_robot[b2]
            if r1 and r2:
                kind = "self"
            elif self._is_pole[g1] or self._is_pole[g2]:
                kind = "pole"
            else:
                kind = "other"
            if kind in kinds:
                if kind == "pole":
                    spring = bool(self._is_spring[g1] or self._is_spring[g2])
                    out.append((b1, b2, kind, -float(c.dist), float(c.pos[2]), spring))
                else:
                    out.append((min(b1, b2), max(b1, b2), kind))
        return out

    def pole_force(self, pen: float, height: float, spring: bool = False) -> float:
        """Estimated force (N) of an upright pole overlapped by ``pen`` m at ``height`` m."""
        if spring:  # a prop on a linear spring (the height plays no part)
            return self.k_spring * pen
        return self.kappa * pen / max(height, self.cfg.h_min) ** 2

    def valid(self, q: np.ndarray) -> bool:
        """Whether configuration ``q`` (n_dof,) rad is acceptable in the configured mode."""
        self.checks += 1
        for c in self._contacts(q):
            kind = c[2]
            if kind == "self":
                if (c[0], c[1]) not in self._self_ok:
                    return False
            elif kind == "other":
                return False
            else:
                pen, h, spring = c[3], c[4], c[5]
                if pen <= 0:
                    continue
                if self.cfg.mode == "free":
                    return False
                if pen > self.cfg.pen_max or self.pole_force(pen, h, spring) > self.cfg.f_bound:
                    return False
        return True

    def segment_valid(self, qa: np.ndarray, qb: np.ndarray) -> bool:
        """Whether the straight joint-space segment ``qa -> qb`` is valid (``qa`` not checked)."""
        n = max(1, int(np.ceil(np.abs(qb - qa).max() / self.cfg.edge_res)))
        return all(self.valid(qa + (qb - qa) * (i / n)) for i in range(1, n + 1))


class _Tree:
    def __init__(self, root: np.ndarray, capacity: int) -> None:
        self.q = np.empty((capacity, len(root)))
        self.parent = np.empty(capacity, dtype=np.int64)
        self.q[0], self.parent[0], self.n = root, -1, 1

    def add(self, q: np.ndarray, parent: int) -> int:
        if self.n == len(self.q):
            self.q = np.concatenate([self.q, np.empty_like(self.q)])
            self.parent = np.concatenate([self.parent, np.empty_like(self.parent)])
        self.q[self.n], self.parent[self.n] = q, parent
        self.n += 1
        return self.n - 1

    def nearest(self, q: np.ndarray) -> int:
        return int(np.argmin(((self.q[: self.n] - q) ** 2).sum(1)))

    def branch(self, i: int) -> list[np.ndarray]:
        out = []
        while i >= 0:
            out.append(self.q[i].copy())
            i = int(self.parent[i])
        return out  # from node i back to the root


def _steer(qa: np.ndarray, qb: np.ndarray, step: float) -> np.ndarray:
    d = qb - qa
    n = np.linalg.norm(d)
    return qb.copy() if n <= step else qa + d * (step / n)


def rrt_connect(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    rng: np.random.Generator,
) -> PlanResult:
    """Bidirectional RRT-Connect (Kuffner & LaValle 2000) from ``q_start`` to ``q_goal``.

    Args:
        checker: validity of configurations and segments.
        q_start, q_goal: (n_dof,) rad.
        q_lo, q_hi: (n_dof,) joint limits, rad; samples are drawn from the box around start
            and goal widened by ``cfg.sample_margin`` and clipped to these limits.
        rng: random stream (the result is a deterministic function of it).

    Returns:
        A :class:`PlanResult`; ``path`` is shortcut-smoothed, (K, n_dof), start to goal.
    """
    cfg = checker.cfg
    t0, checks0 = time.perf_counter(), checker.checks
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    sv, gv = checker.valid(q_start), checker.valid(q_goal)

    def result(ok, path, it, nodes):
        return PlanResult(
            ok, path, it, checker.checks - checks0, time.perf_counter() - t0, sv, gv, nodes
        )

    if not (sv and gv):
        return result(False, None, 0, 0)
    if checker.segment_valid(q_start, q_goal):
        return result(True, np.stack([q_start, q_goal]), 0, 2)
    lo = np.maximum(np.minimum(q_start, q_goal) - cfg.sample_margin, q_lo)
    hi = np.minimum(np.maximum(q_start, q_goal) + cfg.sample_margin, q_hi)
    ta, tb = _Tree(q_start, 1024), _Tree(q_goal, 1024)
    a_is_start = True
    for it in range(1, cfg.max_iters + 1):
        q_rand = tb.q[0] if rng.uniform() < cfg.goal_bias else rng.uniform(lo, hi)
        # extend tree a one step toward the sample
        i_near = ta.nearest(q_rand)
        q_new = _steer(ta.q[i_near], q_rand, cfg.step)
        if checker.segment_valid(ta.q[i_near], q_new):
            i_new = ta.add(q_new, i_near)
            # connect tree b toward the new node, step by step
            j = tb.nearest(q_new)
            while True:
                q_next = _steer(tb.q[j], q_new, cfg.step)
                if not checker.segment_valid(tb.q[j], q_next):
                    break
                j = tb.add(q_next, j)
                if np.array_equal(q_next, q_new):
                    half_a, half_b = ta.branch(i_new)[::-1], tb.branch(j)[1:]
                    path = np.stack(half_a + half_b)
                    if not a_is_start:
                        path = path[::-1]
                    path = shortcut(checker, path, cfg.shortcut_iters, rng)
                    return result(True, path, it, ta.n + tb.n)
        ta, tb, a_is_start = tb, ta, not a_is_start
    return result(False, None, cfg.max_iters, ta.n + tb.n)


def shortcut(
    checker: CollisionChecker, path: np.ndarray, iters: int, rng: np.random.Generator
) -> np.ndarray:
    """Random shortcutting: replace sub-paths by straight segments that are valid.

    Args:
        path: (K, n_dof) rad.

    Returns:
        (K', n_dof) rad, K' <= K, same endpoints.
    """
    path = [p for p in path]
    for _ in range(iters):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), size=2, replace=False))
        if j - i < 2:
            continue
        if checker.segment_valid(path[i], path[j]):
            path = path[: i + 1] + path[j:]
    return np.stack(path)


def ik_project(
    robot, q: np.ndarray, pos: np.ndarray, rot: np.ndarray, iters: int = 15, damping: float = 0.05
) -> np.ndarray:
    """Damped least-squares IK from seeds ``q`` (M, n_dof) toward a pose, batched.

    Args:
        robot: :class:`~tactic.robots.Robot` kinematics.
        q: (M, n_dof) seed configurations, rad.
        pos: (3,) target end-effector position, m; rot: (3, 3) target rotation.

    Returns:
        (M, n_dof) rad, clipped to the joint limits.
    """
    import torch

    dt = robot.q_min.dtype
    qt = torch.as_tensor(q, dtype=dt).clone()
    p_g, R_g = torch.as_tensor(pos, dtype=dt), torch.as_tensor(rot, dtype=dt)
    eye = torch.eye(6, dtype=dt)
    for _ in range(iters):
        p, R = robot.ee_pose(qt)
        e_rot = 0.5 * torch.cross(R, R_g.expand_as(R), dim=-2).sum(-1)  # (M, 3), small-angle
        e = torch.cat([p_g - p, e_rot], -1)  # (M, 6)
        J = robot.ee_jacobian(qt)  # (M, 6, n)
        A = J @ J.transpose(-1, -2) + damping**2 * eye
        qt = qt + (J.transpose(-1, -2) @ torch.linalg.solve(A, e[..., None]))[..., 0]
        qt = torch.maximum(torch.minimum(qt, robot.q_max), robot.q_min)
    return qt.numpy()


def repair(
    checker: CollisionChecker,
    q: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    rng: np.random.Generator,
    project=None,
    accept=None,
) -> np.ndarray | None:
    """``q`` itself if valid, else a nearby valid configuration, or None.

    Candidates are drawn at growing radii (``cfg.repair_sigmas``), optionally projected
    (e.g. back onto the goal pose by :func:`ik_project`) and filtered, and tried nearest first.

    Args:
        q: (n_dof,) rad.
        project: optional map (M, n_dof) -> (M, n_dof) applied to the candidates.
        accept: optional filter, (M, n_dof) -> (M,) bool, e.g. "still reaches the goal pose".
    """
    cfg = checker.cfg
    if checker.valid(q):
        return q
    for sigma in cfg.repair_sigmas:
        cand = np.clip(q + rng.normal(0.0, sigma, (cfg.repair_samples, len(q))), q_lo, q_hi)
        if project is not None:
            cand = project(cand)
        if accept is not None:
            cand = cand[accept(cand)]
        cand = cand[np.argsort(np.linalg.norm(cand - q, axis=1))]
        for c in cand:
            if checker.valid(c):
                return c
    return None


def plan(env, cfg: RRTConfig | None = None, seed: int = 0) -> PlanResult:
    """Plan from the current layout's ``q_start`` to its goal in a reset arm env.

    The env is a task with an end-effector goal: ``env.layout`` holds ``q_start`` and
    ``q_goal`` (n_dof,) rad, and ``env.goal_pos`` (3,) m and ``env.goal_rot`` (3, 3) are the
    target pose (the Maze, Reach; Bed Bathing: its first subgoal).

    Endpoints are repaired first (:func:`repair`): the goal is a task-space pose, so an
    invalid ``q_goal`` may be replaced by a valid configuration whose end-effector stays within
    ``goal_pos_tol`` / ``goal_rot_tol`` of the target; an invalid start by a valid neighbour
    (the path then begins at the true ``q_start``: leaving the initial overlap is the
    first segment). The environment's simulator state is not modified.

    A layout whose goal is a sequence (``"q_subgoals"`` (G, n_dof), the first being
    ``"q_goal"``: Bed Bathing's approach and wipe points) gets a path that goes on through the
    others; the task made those steps (the wipe, in contact by design), so they are not
    checked.
    """
    import torch

    cfg = cfg or RRTConfig()
    t0 = time.perf_counter()
    checker = CollisionChecker(env, cfg)
    rng = np.random.default_rng(seed)
    lo, hi = env.robot.q_min.numpy(), env.robot.q_max.numpy()
    q_s = np.asarray(env.layout["q_start"], float)
    q_g = np.asarray(env.layout["q_goal"], float)

    def reaches_goal(qs: np.ndarray) -> np.ndarray:
        p, R = env.robot.ee_pose(torch.as_tensor(qs, dtype=env.robot.q_min.dtype))
        p, R = p.double().numpy(), R.double().numpy()
        c = (np.einsum("ij,nij->n", env.goal_rot, R) - 1) / 2
        ang = np.arccos(np.clip(c, -1, 1))
        return (np.linalg.norm(p - env.goal_pos, axis=1) <= cfg.goal_pos_tol) & (
            ang <= cfg.goal_rot_tol
        )

    s = repair(checker, q_s, lo, hi, rng)
    g = repair(
        checker,
        q_g,
        lo,
        hi,
        rng,
        project=lambda qs: ik_project(env.robot, qs, env.goal_pos, env.goal_rot),
        accept=reaches_goal,
    )
    if s is None or g is None:
        res = PlanResult(
            False, None, 0, checker.checks, time.perf_counter() - t0, s is not None, g is not None
        )
    else:
        res = rrt_connect(checker, s, g, lo, hi, rng)
        res.checks = checker.checks
        res.seconds = time.perf_counter() - t0
        if res.path is not None and s is not q_s:
            res.path = np.concatenate([q_s[None], res.path])
        more = env.layout.get("q_subgoals")
        if res.path is not None and more is not None and len(more) > 1:
            res.path = np.concatenate([res.path, np.asarray(more, float)[1:]])
    res.start_repaired = s is not q_s
    res.goal_repaired = g is not q_g
    res.info["mode"] = cfg.mode
    return res


def densify(path: np.ndarray, res: float) -> np.ndarray:
    """Waypoints (K', n_dof) along ``path`` (K, n_dof) no more than ``res`` rad apart (inf-norm)."""
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(np.ceil(np.abs(b - a).max() / res)))
        out.extend(a + (b - a) * (i / n) for i in range(1, n + 1))
    return np.stack(out)


def free_vs_contact(
    n_seeds: int = 100,
    first_seed: int = 0,
    cfg: RRTConfig | None = None,
    task: str = "maze",
    progress: bool = True,
) -> dict:
    """How often each validity mode finds a path within the same budget, over Maze seeds.

    For each layout seed the same planner budget runs in ``"free"`` and ``"contact"`` mode
    (same RNG seed). This measures whether the Maze really needs whole-arm contact.

    Returns:
        ``{"free": {...}, "contact": {...}, "config": ..., "per_seed": [...]}`` where each mode
        reports ``success_rate``, ``start_valid_rate``, ``goal_valid_rate``, medians of
        iterations / checks / seconds / path length over successes, and ``straight_line_hits``
        (fraction of layouts where the straight joint-space line start -> goal hits a pole).
    """
    from tqdm import tqdm

    from tactic.envs import make

    base = cfg or RRTConfig()
    env = make(task, seed=first_seed, images=False)
    rows = []
    seeds = range(first_seed, first_seed + n_seeds)
    for s in tqdm(seeds, desc="RRT free vs contact", disable=not progress):
        env.set_seed(s)
        env.reset()
        row = {"seed": s, "straight_line_hits": bool(env.straight_line_collides())}
        for mode in MODES:
            r = plan(env, RRTConfig(**{**asdict(base), "mode": mode}), seed=s)
            row[mode] = {
                "success": r.success,
                "start_valid": r.start_valid,
                "goal_valid": r.goal_valid,
                "start_repaired": r.start_repaired,
                "goal_repaired": r.goal_repaired,
                "iters": r.iters,
                "checks": r.checks,
                "seconds": r.seconds,
                "length": r.length(),
            }
        rows.append(row)
    env.close()
    out: dict = {"n_seeds": n_seeds, "first_seed": first_seed, "config": asdict(base)}
    for mode in MODES:
        rs = [r[mode] for r in rows]
        ok = [r for r in rs if r["success"]]

        def med(k, ok=ok):
            return float(np.median([r[k] for r in ok])) if ok else float("nan")

        out[mode] = {
            "success_rate": len(ok) / len(rs),
            "start_valid_rate": float(np.mean([r["start_valid"] for r in rs])),
            "goal_valid_rate": float(np.mean([r["goal_valid"] for r in rs])),
            "start_repaired_rate": float(np.mean([r["start_repaired"] for r in rs])),
            "goal_repaired_rate": float(np.mean([r["goal_repaired"] for r in rs])),
            "median_iters": med("iters"),
            "median_checks": med("checks"),
            "median_seconds": med("seconds"),
            "median_length_rad": med("length"),
            "mean_seconds_all": float(np.mean([r["seconds"] for r in rs])),
        }
    out["straight_line_hits"] = float(np.mean([r["straight_line_hits"] for r in rows]))
    out["contact_only"] = float(
        np.mean([r["contact"]["success"] and not r["free"]["success"] for r in rows])
    )
    out["per_seed"] = rows
    return out
