"""Planner benchmarks behind ``tactic bench planner`` and ``tactic bench controller``.

Three parts:

1. **Latency of our planning step** at the paper's size (N=100, H=8) and a STORM-like size
   (N=1000, H=30), with and without active contacts (which enable shaping and the QP),
   split into sampling+shaping+QP, rollout, cost and update (medians over repeats).
2. **Side by side with what users would pick instead** on one plain 7-DoF reaching
   problem with the same cost (end-effector pose + action terms of Appendix E, evaluated by
   our tensorised FK for everyone): torchrl's ``MPPIPlanner`` over a ``ModelBasedEnvBase``
   wrapping the same kinematic model, and ``pytorch_mppi`` (optional: ``pip install
   pytorch_mppi``), and ours again drawing fresh noise every step (``tactic_fresh_noise``)
   as the peers do, since by default ours reuses one precomputed batch (STORM): that row is
   the equal-work comparison. Reported: latency per planning step, and the task cost each
   reaches in closed loop when every control step gets the same wall-clock budget (each
   planner iterates as often as the budget allows, at least once).
3. **Full control steps** of any registered controller in a real episode
   (:func:`bench_controller`): the controller call, the environment step and steps/s for
   every one, and the MPPI planner's stage breakdown for TACTIC and its variants.

Times are taken by :func:`tactic.bench.timing.median_ms` (and :func:`~tactic.bench.timing.timed`
inside a control loop); the closed loop's per-step budget is a deadline, not a measurement.
"""

from __future__ import annotations

import importlib.util
import time

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from tactic import keys
from tactic.bench.timing import median_ms, timed
from tactic.geometry import mat_to_quat
from tactic.planners.costs import (
    KinematicCost,
    KinematicCostConfig,
    action_cost,
    ee_pose_cost,
    goal_rotation,
    joint_limit_cost,
)
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.planners.rollout import KinematicRollout
from tactic.robots import load_robot

# the Gen3 problem of the figures in docs/benchmarks.md: start and goal offset, rad (7,)
Q0 = (0.0, 0.3, 3.1, -1.6, 0.0, -0.9, 1.6)
DQ_GOAL = (0.4, 0.35, 0.0, 0.5, 0.3, -0.3, 0.2)
DT = 0.025  # s, control period of the peers' integrator (40 Hz, as the planner's)


def _quat(R: torch.Tensor) -> torch.Tensor:
    return torch.tensor(mat_to_quat(R.double().numpy()), dtype=torch.float32)


def reaching_problem(robot, forces: torch.Tensor | None = None) -> TensorDict:
    """State TensorDict of the benchmark: start q, a reachable goal pose, optional forces.

    ``forces`` (n_taxels,) N; zero by default.
    """
    q0 = torch.tensor(Q0, dtype=torch.float32)
    if q0.numel() != robot.n_dof:
        raise ValueError(f"the reaching problem is posed for 7 joints, robot has {robot.n_dof}")
    p, R = robot.ee_pose((q0 + torch.tensor(DQ_GOAL)).to(robot.q_min))
    return TensorDict(
        {
            keys.OBS: {
                "q": q0,
                "qd": torch.zeros(robot.n_dof),
                "tactile": torch.zeros(robot.n_taxels) if forces is None else forces,
            },
            keys.GOAL: {"ee_pos": p.float(), "ee_quat": _quat(R)},
        },
        batch_size=[],
    )


def bench_latency(
    sizes=((100, 8), (1000, 30)), repeats: int | None = None, seconds: float = 1.5
) -> list[dict]:
    """Split latency of one TACTIC-K planning step (medians, ms).

    Args:
        repeats: timed steps per configuration; by default as many as fit in ``seconds``
            (at least 30, at most 1000), so the median of a 2 ms step rests on hundreds of
            samples and a brief slowdown of a shared machine does not move it.
    """
    robot = load_robot().float()
    rows = []
    for n, h in sizes:
        for contacts in (0, 2):
            forces = torch.zeros(robot.n_taxels)
            if contacts:
                forces[[3, 8]] = 20.0  # above F_safe: shaping and the safety QP both run
            state = reaching_problem(robot, forces)
            cfg = MPPIConfig(n_particles=n, horizon=h)
            mppi = MPPI(robot, KinematicRollout(robot, cfg.dt), KinematicCost(robot), cfg)
            step = median_ms(lambda m=mppi, s=state: m.plan(s), 5, warmup=0)["median_ms"] / 1e3
            reps = repeats if repeats is not None else int(min(1000, max(30, seconds / step)))
            parts = {k: [] for k in ("sample_ms", "rollout_ms", "cost_ms", "update_ms")}

            def collect(_, m=mppi, parts=parts) -> None:
                for k, v in parts.items():
                    v.append(m.stats[k])

            total = median_ms(lambda m=mppi, s=state: m.plan(s), reps, warmup=0, after=collect)
            rows.append(
                {
                    "n_particles": n,
                    "horizon": h,
                    "active_contacts": contacts,
                    "steps": reps,
                    "total_median_ms": total["median_ms"],
                    "total_p90_ms": total["p90_ms"],
                    **{
                        k.replace("_ms", "_median_ms"): float(np.median(v))
                        for k, v in parts.items()
                    },
                }
            )
    return rows


# ----------------------------------------------------------------------------- peers
class _Reach:
    """The shared reaching cost on batched joint states, (K, n_dof) -> (K,) per step.

    The same terms and weights as :class:`KinematicCost` without contacts (joint limits,
    end-effector pose, action), computed with pure functions (no TensorDict per call).
    """

    def __init__(self, robot, state):
        self.cfg = KinematicCostConfig(w_coll=0.0)
        self.robot = robot
        self.goal_pos = state.get(keys.GOAL_POS)
        self.goal_rot = goal_rotation(state.get(keys.GOAL_QUAT), self.goal_pos)

    def step_cost(self, q: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        c = self.cfg
        p, R = self.robot.ee_pose(q)
        c_pos, c_rot = ee_pose_cost(p, R, self.goal_pos, self.goal_rot, c.sigma_p, c.sigma_r)
        lim = joint_limit_cost(q, self.robot.q_min, self.robot.q_max)
        return c.w_lim * lim + c.w_ee_pos * c_pos + c.w_ee_rot * c_rot + c.w_u * action_cost(u)


def _ours(robot, state, n, h, fixed_samples: bool = True):
    cfg = MPPIConfig(n_particles=n, horizon=h, fixed_samples=fixed_samples)
    cfg.shaping.use_shaping = cfg.shaping.use_qp = False  # plain reaching: no contacts
    mppi = MPPI(
        robot,
        KinematicRollout(robot, cfg.dt),
        KinematicCost(robot, KinematicCostConfig(w_coll=0.0)),
        cfg,
    )

    def plan(st):
        mppi.plan(st)
        return mppi.mu[0].clone()

    def commit(a):
        mppi.shift(1)
        return a

    return plan, commit, True


def _pytorch_mppi(robot, state, n, h):
    from pytorch_mppi import MPPI as PMPPI

    reach = _Reach(robot, state)
    n_dof = robot.n_dof
    sigma = torch.eye(n_dof) * 0.3**2
    ctrl = PMPPI(
        lambda x, u: x + DT * u,
        reach.step_cost,
        n_dof,
        sigma,
        num_samples=n,
        horizon=h,
        lambda_=1.0,
        u_min=-robot.qd_max,
        u_max=robot.qd_max,
    )

    def plan(st):
        return ctrl.command(st.get(keys.Q), shift_nominal_trajectory=False)

    def commit(a):
        ctrl.shift_nominal_trajectory()
        return a

    return plan, commit, True


def _torchrl_mppi(robot, state, n, h):
    from torchrl.data import Composite, Unbounded
    from torchrl.envs.model_based import ModelBasedEnvBase
    from torchrl.modules.planners import MPPIPlanner
    from torchrl.objectives.value import TDLambdaEstimator

    reach = _Reach(robot, state)
    n_dof = robot.n_dof

    class KinematicWorld(torch.nn.Module):
        def forward(self, q, u):
            q1 = q + DT * u
            cost = reach.step_cost(q1.reshape(-1, n_dof), u.reshape(-1, n_dof))
            return q1, -cost.reshape(*q.shape[:-1], 1)

    world = TensorDictModule(KinematicWorld(), in_keys=["q", "action"], out_keys=["q", "reward"])

    class Env(ModelBasedEnvBase):
        def __init__(self):
            super().__init__(world_model=world, batch_size=torch.Size([]))
            self.observation_spec = Composite(q=Unbounded(shape=(n_dof,)))
            self.action_spec = Unbounded(shape=(n_dof,))
            self.reward_spec = Unbounded(shape=(1,))

        def _reset(self, td=None):
            return TensorDict({"q": torch.tensor(Q0)}, batch_size=[])

    env = Env()

    class Zero(torch.nn.Module):
        def forward(self, q):
            return q.new_zeros(*q.shape[:-1], 1)

    value = TensorDictModule(Zero(), in_keys=["q"], out_keys=["state_value"])
    adv = TDLambdaEstimator(gamma=0.98, lmbda=0.95, value_network=value)
    # temperature 1 overflows exp(temperature * advantage) at these cost scales (torchrl does
    # not subtract the maximum); 0.02 keeps it finite
    planner = MPPIPlanner(
        env, adv, temperature=0.02, planning_horizon=h, optim_steps=1, num_candidates=n, top_k=n
    )

    def plan(st):
        td = TensorDict({"q": st.get(keys.Q)}, batch_size=[])
        return planner(td).get("action").clamp(-robot.qd_max, robot.qd_max)

    # torchrl resets its sampling distribution at every call: more calls do not refine
    return plan, (lambda a: a), False


def _ours_fresh(robot, state, n, h):
    """Ours drawing a new Halton batch every step, as the peers draw new Gaussian noise: the
    row that compares equal work (the default reuses one precomputed batch, STORM-style)."""
    return _ours(robot, state, n, h, fixed_samples=False)


PEERS = {
    "tactic": _ours,
    "tactic_fresh_noise": _ours_fresh,
    "pytorch_mppi": _pytorch_mppi,
    "torchrl_mppi": _torchrl_mppi,
}


def bench_peers(
    sizes=((100, 8), (1000, 30)),
    repeats: int = 20,
    steps: int = 60,
    budget_ms: float | None = None,
    trials: int = 3,
) -> list[dict]:
    """Latency per planning step and closed-loop reaching cost for an equal time budget.

    ``budget_ms`` per control step defaults to 1.5x our own median step time at that size.
    The peers sample with torch's global generator, so each closed loop runs ``trials``
    times with ``torch.manual_seed(trial)`` and the mean, min and max cost are reported
    (ours is deterministic up to how many iterations fit in the budget).
    """
    robot = load_robot().float()
    rows = []
    for n, h in sizes:
        latency = {}
        for name, make in PEERS.items():
            if name == "pytorch_mppi" and importlib.util.find_spec("pytorch_mppi") is None:
                continue
            plan, _, _ = make(robot, reaching_problem(robot), n, h)
            st = reaching_problem(robot)
            latency[name] = median_ms(lambda p=plan, s=st: p(s), repeats, warmup=3)
        budget = budget_ms or 1.5 * latency["tactic"]["median_ms"]
        for name in latency:
            costs, errors, iters = [], [], []
            for trial in range(trials):
                torch.manual_seed(trial)
                cost, err, it = _closed_loop(robot, name, n, h, steps, budget)
                costs.append(cost)
                errors.append(err)
                iters.extend(it)
            rows.append(
                {
                    "planner": name,
                    "n_particles": n,
                    "horizon": h,
                    "step_median_ms": latency[name]["median_ms"],
                    "step_p90_ms": latency[name]["p90_ms"],
                    "budget_ms": budget,
                    "iterations_per_step_mean": float(np.mean(iters)),
                    "closed_loop_cost": float(np.mean(costs)),
                    "closed_loop_cost_min": float(np.min(costs)),
                    "closed_loop_cost_max": float(np.max(costs)),
                    "trials": trials,
                    "final_ee_error_m": float(np.mean(errors)),
                }
            )
    return rows


def _closed_loop(robot, name: str, n: int, h: int, steps: int, budget: float):
    """One closed-loop reach with a per-step wall-clock budget: (cost, final EE error, iters)."""
    plan, commit, refinable = PEERS[name](robot, reaching_problem(robot), n, h)
    st = reaching_problem(robot)
    q = st.get(keys.Q).clone()
    reach = _Reach(robot, st)
    running, iters = 0.0, []
    for _ in range(steps):
        st.set(keys.Q, q)
        t_end = time.perf_counter() + budget / 1e3
        a, k = plan(st), 1
        while refinable and time.perf_counter() < t_end:
            a, k = plan(st), k + 1
        iters.append(k)
        u = commit(a).reshape(robot.n_dof).clamp(-robot.qd_max, robot.qd_max)
        q = q + DT * u
        running += float(reach.step_cost(q[None], u[None])[0])
    p, _ = robot.ee_pose(q)
    return running, float((p - st.get(keys.GOAL_POS)).norm()), iters


def bench_controller(
    name: str = "tactic",
    steps: int = 120,
    seed: int = 0,
    task: str = "maze",
    untrained: bool = False,
    env_options: dict | None = None,
    **controller_kwargs,
) -> dict:
    """Latency of full control steps of controller ``name`` in a real episode of ``task``.

    Every registered controller gets the generic figures (median / p90 ms over ``steps``
    steps, episodes restarted when they end): the controller call (``call``; also its mean
    and maximum, since a chunking policy such as Diffusion Policy pays its sampling every
    few steps), the proximity mask plus the call (``controller``: what a real robot's
    controller computes; the camera and physics of a real robot are not part of it), the
    environment step (``env_step``, with the environment's own parts: render, mask, ...),
    the whole simulated step (``control_step``) and ``steps_per_s``, simulated control steps
    per second of wall time (calls plus environment steps).

    A controller that plans with :class:`~tactic.planners.mppi.MPPI` (TACTIC and its
    variants, paper Appendix A) adds its breakdown: sampling + shaping + QP, kinematic
    rollout, latent (draft) rollout and decoding, full-model re-scoring, scoring, MPPI
    update, the fraction of steps on the full model, and the call again as ``planner``.

    Args:
        name: a registered controller.
        steps: timed control steps.
        seed: the episode seed.
        task: a registered task.
        untrained: build the controller's model untrained from its shipped config
            (:mod:`tactic.bench.untrained`; TD-MPC2, DreamerV3) and time that: the result
            says ``"untrained": true`` and describes the weights.
        env_options: keywords of ``tactic.envs.make`` (e.g. ``image_size``).
        **controller_kwargs: keywords of ``make_controller`` (checkpoints, configs).

    Raises:
        FileNotFoundError: a checkpoint the controller needs is missing (from the
            controller; pass it, or ``untrained=True`` where :data:`~tactic.bench.
            untrained.UNTRAINED` has the controller).
        ValueError: ``untrained`` together with the checkpoint it replaces.
    """
    bench = ControllerBench(name, seed, task, untrained, env_options, **controller_kwargs)
    try:
        bench.run(steps)
    finally:
        bench.close()
    return bench.result()


class ControllerBench:
    """One controller in its own seeded episode of ``task``, timed step by step.

    :func:`bench_controller` is ``run(steps)`` once; calling :meth:`run` on several benches in
    turn interleaves them, so that controllers compared on a shared, loaded machine see the
    same load (``scripts/bench_controllers.py``). The arguments are those of
    :func:`bench_controller`.
    """

    def __init__(
        self,
        name: str = "tactic",
        seed: int = 0,
        task: str = "maze",
        untrained: bool = False,
        env_options: dict | None = None,
        **controller_kwargs,
    ) -> None:
        import tempfile

        from tactic.envs import make
        from tactic.planners.controller import CONTROLLERS, make_controller

        info = CONTROLLERS[name]  # an unknown name: KeyError listing the known ones
        self.name, self.task, self.seed = name, task, seed
        self.env = env = make(task, seed=seed, images=info.uses_images, **(env_options or {}))
        self.weights = None
        with tempfile.TemporaryDirectory(prefix="tactic-untrained-") as tmp:
            try:
                if untrained:
                    self.weights = _untrained_weights(
                        name, info.uses_images, env, tmp, controller_kwargs
                    )
                    controller_kwargs = {**controller_kwargs, **self.weights["checkpoint"]}
                self.ctrl = make_controller(name, task=env.task, **controller_kwargs)
            except BaseException:
                env.close()
                raise
        mppi = getattr(self.ctrl, "mppi", None)
        self.breakdown = isinstance(mppi, MPPI)  # TACTIC's planner: its own stage timings
        self.parts: dict[str, list[float]] = {}
        self.steps = 0
        env.set_seed(seed)
        self.td = env.reset()
        self._reset_controller()

    def _reset_controller(self) -> None:
        ctrl = self.ctrl
        ctrl.reset(self.env.goal_observation() if ctrl.needs_goal_observation else None)

    def _add(self, k: str, v: float) -> None:
        self.parts.setdefault(k, []).append(float(v))

    def run(self, steps: int) -> None:
        """``steps`` more control steps of the episode (a new one starts when it ends)."""
        env, ctrl, add = self.env, self.ctrl, self._add
        mppi = ctrl.mppi if self.breakdown else None
        model = mppi.model if self.breakdown else None
        td = self.td
        for _ in range(steps):
            own: dict[str, float] = {}
            with timed(own, "planner"):
                ctrl(td)
            with timed(own, "env_step"):
                out = env.step(td)["next"]
            if self.breakdown:
                st = mppi.stats
                for k in ("sample_ms", "cost_ms", "update_ms"):
                    add(k, st[k])
                tm = getattr(model, "timings", {})
                for k in ("encode_ms", "kinematic_ms", "latent_ms", "decode_ms", "rescore_ms"):
                    if k in tm:
                        add(k, tm[k])
                if not tm:
                    add("kinematic_ms", st["rollout_ms"])
                if "full_model_all" in tm:
                    add("full_model_all", tm["full_model_all"])
            for k, v in env.timings.items():
                add(k, v)
            if self.breakdown:
                add("planner_ms", own["planner_ms"])
            add("call_ms", own["planner_ms"])
            # what the controller itself spends: the proximity mask (computed with the
            # observation) and the controller call; simulation and rendering stand in for
            # hardware
            add("controller_ms", own["planner_ms"] + env.timings.get("mask_ms", 0.0))
            add("env_step_ms", own["env_step_ms"])
            add("control_step_ms", own["planner_ms"] + own["env_step_ms"])
            td = out
            if out.get(keys.DONE).item():
                td = env.reset()
                self._reset_controller()
            self.steps += 1
        self.td = td

    def close(self) -> None:
        self.env.close()

    def result(self) -> dict:
        """The figures of the steps run so far (see :func:`bench_controller`).

        Raises:
            ValueError: no step has run yet.
        """
        if self.steps == 0:
            raise ValueError(f"{self.name}: no control step timed yet (run(steps) first)")
        parts = self.parts
        res = {"controller": self.name, "task": self.task, "steps": self.steps,
               "untrained": self.weights is not None}  # fmt: skip
        if self.weights is not None:
            res["weights"] = self.weights["info"]
        for k, v in parts.items():
            if k == "full_model_all":
                res["fraction_steps_full_model"] = float(np.mean(v))
                continue
            res[k.replace("_ms", "_median_ms")] = float(np.median(v))
            res[k.replace("_ms", "_p90_ms")] = float(np.percentile(v, 90))
        res["call_mean_ms"] = float(np.mean(parts["call_ms"]))
        res["call_max_ms"] = float(np.max(parts["call_ms"]))
        res["steps_per_s"] = 1e3 * self.steps / float(np.sum(parts["control_step_ms"]))
        return res


def _untrained_weights(name: str, images: bool, env, tmp: str, controller_kwargs: dict) -> dict:
    """The untrained checkpoint of ``name`` for ``env``, written in ``tmp``."""
    from tactic.bench.untrained import UNTRAINED, untrained_checkpoint

    if name not in UNTRAINED:
        raise ValueError(
            f"controller {name!r} has no untrained build (those with one: {sorted(UNTRAINED)}); "
            "it ships its checkpoints or needs none"
        )
    keyword = UNTRAINED[name].keyword
    if controller_kwargs.get(keyword) is not None:
        raise ValueError(f"untrained replaces the {keyword} checkpoint: give one or the other")
    size = None
    if images:
        obs = env.reset()
        size = tuple(obs.get(keys.RGB).shape[-3:-1])  # (H, W) px
    out = untrained_checkpoint(name, env.task, size, f"{tmp}/{keyword}_untrained.ckpt")
    info = out.pop("info")
    info["note"] = (
        "untrained weights (seeded initialisation of the config's model): the "
        "timings hold, the actions are meaningless"
    )
    return {"checkpoint": out, "info": info}
