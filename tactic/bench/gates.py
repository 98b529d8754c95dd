"""Gates that say whether a world model can help the planner (issue 14, item 2).

Measured on *real planning states*: the controller runs closed loop on a few seeds, and at
recorded steps the planner's own candidate batch is drawn (:meth:`MPPI.sample` on that
step's state, exactly the batch :meth:`MPPI.step` then scores) and scored by the model;
a subset of the candidates is replayed open-loop in the simulator from the same state.

- **action sensitivity**: the spread across candidates (std over the N candidates,
  averaged over latent dimensions) of the predicted end-of-horizon latent, divided by the
  model's own error at that horizon (RMS over dimensions of the predicted latent after the
  H actions the planner actually executed, against the encoder's latent of the observation
  that followed them). The same ratio for c_goal: its std over candidates against
  ``|c_goal(predicted) - c_goal(encoded truth)|`` on the executed actions. Pass: > 1.
- **ranking signal**: Spearman correlation, per state, between each cost term of a
  candidate (c_goal, the value term, the total planner cost, ...) and the true outcome of
  executing that candidate open-loop (end-effector goal distance after H steps; the largest
  skin force on the way). Pass: mean over states clearly > 0.
- **latent error at steps 1/2/4/8** against the copy-last baseline (``z_t`` for every
  ``z_{t+k}``), on the same executed actions.

    from tactic.bench.gates import bench_gates
    bench_gates("tactic", seeds=(0, 1), states=20, candidates=10)

The functions below are the reusable parts: :class:`SimSnapshot` (restore the simulator
exactly), :func:`replay` (one candidate open-loop), :func:`record_states` (the closed loop
with the planner's candidate batches), :func:`spearman` and the gate statistics.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from contextlib import contextmanager

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from tactic import keys
from tactic.planners.costs import discounted_sum
from tactic.planners.interfaces import is_latent

log = logging.getLogger(__name__)

HORIZON_STEPS = (1, 2, 4, 8)  # k of the latent error at step k


# ------------------------------------------------------------------ simulator state
@dataclasses.dataclass
class SimSnapshot:
    """Everything an :class:`~tactic.envs.arm.ArmEnv` step depends on, copied.

    MuJoCo's state (qpos, qvel, act, mocap, ctrl, time, warm start, applied forces), the
    impedance controller's reference ``q_des``, the skin's filter, offsets and last reading,
    the episode clock and step count, and the noise generator's state.
    """

    data: mujoco.MjData
    q_des: np.ndarray
    skin: dict
    time: float
    steps: int
    rng: dict

    @classmethod
    def take(cls, env) -> SimSnapshot:
        skin = {k: copy.deepcopy(v) for k, v in vars(env.skin).items() if _mutable_skin(k)}
        return cls(
            data=copy.copy(env.data),
            q_des=env.controller.q_des.copy(),
            skin=skin,
            time=env._time,
            steps=env._steps,
            rng=copy.deepcopy(env._rng.bit_generator.state),
        )

    def restore(self, env) -> None:
        """Put ``env`` back in this state (the snapshot itself is not consumed)."""
        d, src = env.data, self.data
        for name in _SIM_STATE:
            getattr(d, name)[:] = getattr(src, name)
        d.time = src.time
        mujoco.mj_forward(env.model, d)  # everything else follows from the state
        env.controller.q_des = self.q_des.copy()
        for k, v in self.skin.items():
            setattr(env.skin, k, copy.deepcopy(v))
        env._time, env._steps = self.time, self.steps
        env._rng.bit_generator.state = copy.deepcopy(self.rng)


# what mj_step reads besides the model (MjData's full physics state and its inputs)
_SIM_STATE = (
    "qpos", "qvel", "act", "mocap_pos", "mocap_quat", "ctrl", "qacc_warmstart",
    "qfrc_applied", "xfrc_applied",
)  # fmt: skip


def _mutable_skin(name: str) -> bool:
    # the skin's per-episode state; the rest (pad geometry, body ids, config) is fixed
    return name in {"filter", "_offset", "_force6", "unsensed", "body_force"}


@contextmanager
def _no_camera(env):
    """Steps without rendering: the outcome needs the simulator, not the images."""
    cam, env.camera = env.camera, None
    try:
        yield
    finally:
        env.camera = cam


def replay(env, actions: torch.Tensor, snapshot: SimSnapshot | None = None) -> dict[str, float]:
    """Execute ``actions`` (H, n) rad/s open-loop from ``snapshot`` (default: now), then
    restore the snapshot.

    Returns:
        ``goal_dist`` (m, end-effector to goal after the H steps), ``goal_rot`` (rad) and
        ``max_force`` (N, the largest skin reading over the H steps).
    """
    snap = snapshot or SimSnapshot.take(env)
    snap.restore(env)
    f_max = 0.0
    with _no_camera(env):
        for u in actions:
            td = env._step(TensorDict({keys.ACTION: u.detach().cpu().float()}, []))
            f_max = max(f_max, float(td.get(keys.TACTILE).max()))
    dp, dr = env.goal_error()
    snap.restore(env)
    return {"goal_dist": dp, "goal_rot": dr, "max_force": f_max}


# ------------------------------------------------------------------ statistics
def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n of a 1-D array, ties given their average rank."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x))
    xs = x[order]
    i = 0
    while i < len(x):  # runs of equal values share the mean of their positions
        j = i
        while j + 1 < len(x) and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return ranks


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two 1-D arrays (NaN when either is constant)."""
    ra, rb = rankdata(a), rankdata(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    den = math.sqrt(float((ra**2).sum() * (rb**2).sum()))
    return float((ra * rb).sum() / den) if den > 0 else float("nan")


def summarize(values: Sequence[float]) -> dict:
    """Mean, 95 % CI of the mean (normal), median, fraction > 0 and count of the finite values."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return {"n": 0, "mean": float("nan")}
    half = 1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
    return {
        "n": len(v),
        "n_undefined": len(values) - len(v),
        "mean": float(v.mean()),
        "ci95": [float(v.mean() - half), float(v.mean() + half)],
        "median": float(np.median(v)),
        "frac_positive": float((v > 0).mean()),
    }


def latent_rms(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """RMS over the last (latent) dimension of ``a - b``: (..., d) -> (...)."""
    return (a - b).square().mean(-1).sqrt()


def candidate_spread(z: torch.Tensor) -> float:
    """Std over candidates, averaged over dimensions: (N, d) -> float."""
    return float(z.std(0).mean())


# ------------------------------------------------------------------ recording
@dataclasses.dataclass
class PlanningState:
    """One recorded planning step: where it was, what the planner drew, what the model said.

    ``scores[name]`` is (N,) per candidate: ``"<fidelity>/<term>"`` for each per-step cost
    term (discounted over the horizon), ``/value`` (the terminal term) and ``/total`` (the
    planner's J); fidelity ``full`` (the world model on every candidate) and, with a draft,
    ``draft`` (the planner's first pass).
    """

    seed: int
    step: int  # control step of the episode
    snapshot: SimSnapshot
    candidates: torch.Tensor  # (N, H, n) rad/s
    scores: dict[str, torch.Tensor]
    z_end_spread: dict[str, float]  # fidelity -> std over candidates of z_hat_{t+H}
    context: tuple | None = None  # (z_ctx (1, L, d), a_ctx (1, L-1, n) or None), latent only


@dataclasses.dataclass
class Episode:
    """A closed loop's record: its planning states, encoded latents and executed actions."""

    seed: int
    states: list[PlanningState]
    latents: list[torch.Tensor]  # z_t (d,) of every control step (latent models)
    actions: list[torch.Tensor]  # (n,) executed at every control step
    success: bool
    z_goal: torch.Tensor | None = None


def _score(mppi, state: TensorDictBase, u: torch.Tensor) -> tuple[dict, dict]:
    """Per-candidate costs of ``u`` (N, H, n) under each fidelity of the planner's model."""
    model = mppi.model
    fidelities = {"full": 1}
    if is_latent(model) and getattr(model, "draft", None) is not None:
        fidelities["draft"] = 0
    scores, spread = {}, {}
    gamma = mppi.cfg.gamma
    for name, full_steps in fidelities.items():
        if is_latent(model):  # the model the planner would use with this many full steps
            saved, model.full_steps_left = model.full_steps_left, full_steps
        try:
            roll = model.rollout(state, u)
        finally:
            if is_latent(model):
                model.full_steps_left = saved
        for term, c in mppi.cost.terms(roll, state).items():
            scores[f"{name}/{term}"] = discounted_sum(c, gamma)
        if mppi.terminal is not None:
            scores[f"{name}/value"] = mppi.terminal(roll, state)
        scores[f"{name}/total"] = mppi.total_cost(roll, state)
        if "latent" in roll.keys():
            spread[name] = candidate_spread(roll.get("latent")[:, -1])
        if not is_latent(model):
            break
    return scores, spread


def record_states(
    env,
    controller,
    seed: int,
    n_states: int,
    every: int = 2,
    start: int | None = None,
    max_steps: int | None = None,
    progress: Callable[[], None] | None = None,
) -> Episode:
    """Run ``controller`` closed loop on ``env`` (reset with ``seed``); record planning states.

    A state is recorded at every ``every``-th step from ``start`` (default: the latent
    context's length L, so the model's context holds real observations) until ``n_states``
    are held; the loop then runs H more steps (the truth of the last state's horizon), or
    stops at success or ``max_steps``.

    Returns:
        The :class:`Episode`; each state's candidates are those :meth:`MPPI.step` scored
        at that step (drawn by :meth:`MPPI.sample` on the same prepared state).
    """
    mppi = controller.mppi
    H = mppi.cfg.horizon
    latent = is_latent(mppi.model)
    start = (mppi.model.L if latent else 1) if start is None else start
    env.set_seed(seed)
    td = env.reset()
    controller.reset(env.goal_observation() if controller.needs_goal_observation else None)
    ep = Episode(seed, [], [], [], False)
    if latent:
        ep.z_goal = mppi.model.z_goal.clone()
    t = 0
    plan_step = mppi.step

    def step(state):  # the planner's own step, with the candidate batch recorded first
        if latent:
            ep.latents.append(mppi.model.z_hist[-1].clone())
        if len(ep.states) < n_states and t >= start and (t - start) % every == 0:
            qp = mppi._qp
            with torch.inference_mode():
                u, _ = mppi.sample(state)
                scores, spread = _score(mppi, mppi.prepare(state), u)
            mppi._qp = qp  # sampling leaves the planner as it was
            ctx = None
            if latent:
                z, a = mppi.model.context()
                ctx = (z.clone(), None if a is None else a.clone())
            ep.states.append(
                PlanningState(seed, t, SimSnapshot.take(env), u.clone(), scores, spread, ctx)
            )
            if progress is not None:
                progress()
        return plan_step(state)

    mppi.step = step
    try:
        limit = max_steps or env.cfg.max_steps
        last = None
        while t < limit:
            td = controller(td)
            ep.actions.append(td.get(keys.ACTION).clone())
            td = env.step(td)["next"]
            t += 1
            if bool(td.get(keys.DONE).item()):
                ep.success = bool(td.get(keys.SUCCESS).item())
                break
            if len(ep.states) >= n_states:
                last = ep.states[-1].step if last is None else last
                if t >= last + H:
                    break
    finally:
        del mppi.step  # back to the class's method
    if latent:  # the latent of the last observation
        ep.latents.append(mppi.model.world.encode(td.select(keys.OBS).unsqueeze(0))[0].clone())
    return ep


# ------------------------------------------------------------------ gates
def replay_outcomes(
    env, ep: Episode, candidates: int, generator: torch.Generator, progress=None
) -> list[dict]:
    """Replay a random subset of ``candidates`` of each state's batch in the simulator.

    Call it before ``env`` is reset again: the snapshots hold the simulator's state, the
    task's goal and layout are the current episode's.

    Returns, per state: ``idx`` (the candidates replayed) and their outcomes (arrays).
    """
    out = []
    for s in ep.states:
        n = s.candidates.shape[0]
        idx = torch.randperm(n, generator=generator)[: min(candidates, n)].sort().values
        res = [replay(env, s.candidates[i], s.snapshot) for i in idx.tolist()]
        out.append({"idx": idx, **{k: np.array([r[k] for r in res]) for k in res[0]}})
        if progress is not None:
            progress()
    return out


def ranking_signal(
    scores: Sequence[dict[str, torch.Tensor]],
    outcomes: Sequence[dict],
    outcome_keys: Sequence[str] = ("goal_dist", "max_force"),
) -> dict:
    """Per-state Spearman correlation of each score with each outcome, summarised.

    Args:
        scores: per state, ``name -> (N,)`` candidate costs.
        outcomes: per state, ``idx`` (the replayed candidates) and outcome arrays.

    Returns:
        ``{score: {outcome: summarize(per-state correlations)}}``.
    """
    out: dict = {}
    for name in scores[0]:
        out[name] = {}
        for ok in outcome_keys:
            rho = [
                spearman(sc[name][o["idx"]].double().cpu().numpy(), o[ok])
                for sc, o in zip(scores, outcomes, strict=True)
            ]
            out[name][ok] = summarize(rho)
    return out


@torch.no_grad()
def horizon_errors(controller, episodes: Sequence[Episode]) -> dict:
    """Model error on the executed actions, per recorded state with a full horizon of truth.

    For state t: z_hat_{t+1..t+H} of the world model from t's context and the H executed
    actions, against the encoded z_{t+1..t+H}; copy-last predicts z_t throughout. c_goal on
    the predicted and on the encoded latents gives the c_goal error.
    """
    mppi = controller.mppi
    hyb, H, gamma = mppi.model, mppi.cfg.horizon, mppi.cfg.gamma
    w_goal = hyb.cfg.w_goal
    err = {k: [] for k in HORIZON_STEPS if k <= H}
    copy_err = {k: [] for k in err}
    end_err, goal_err, spread_ratio, goal_ratio = [], [], [], []
    for ep in episodes:
        for s in ep.states:
            if s.step + H >= len(ep.latents) or s.step + H > len(ep.actions):
                continue  # the episode ended inside this horizon
            z_ctx, a_ctx = s.context
            a = torch.stack(ep.actions[s.step : s.step + H])[None].to(z_ctx)  # (1, H, n)
            z_hat = hyb.world.rollout(z_ctx, a, a_ctx)[0].to(z_ctx)  # (H, d)
            z_true = torch.stack(ep.latents[s.step + 1 : s.step + H + 1]).to(z_ctx)  # (H, d)
            z_t = ep.latents[s.step].to(z_ctx)
            rms = latent_rms(z_hat, z_true)  # (H,)
            rms_copy = latent_rms(z_t, z_true)
            for k in err:
                err[k].append(float(rms[k - 1]))
                copy_err[k].append(float(rms_copy[k - 1]))
            e = float(rms[-1])
            end_err.append(e)
            zg = ep.z_goal.to(z_ctx)

            def c_goal(z, zg=zg):
                return float(discounted_sum(w_goal * (z - zg).square().mean(-1), gamma))

            g_err = abs(c_goal(z_hat) - c_goal(z_true))
            goal_err.append(g_err)
            spread_ratio.append(s.z_end_spread["full"] / max(e, 1e-12))
            goal_ratio.append(float(s.scores["full/goal"].std()) / max(g_err, 1e-12))
    return {
        "n_states": len(end_err),
        "latent_rms_error": {
            f"step_{k}": {
                "model": float(np.mean(err[k])),
                "copy_last": float(np.mean(copy_err[k])),
                "ratio": float(np.mean(err[k]) / max(np.mean(copy_err[k]), 1e-12)),
            }
            for k in err
        }
        if end_err
        else {},
        "end_latent_error": summarize(end_err),
        "c_goal_error": summarize(goal_err),
        "per_state_latent_ratio": summarize(spread_ratio),
        "per_state_c_goal_ratio": summarize(goal_ratio),
    }


def sensitivity(states: Sequence[PlanningState], errors: dict) -> dict:
    """Action sensitivity: mean spreads across candidates over the mean model errors."""
    out = {}
    for fid in states[0].z_end_spread:
        z = float(np.mean([s.z_end_spread[fid] for s in states]))
        g = float(np.mean([float(s.scores[f"{fid}/goal"].std()) for s in states]))
        e, ge = errors["end_latent_error"]["mean"], errors["c_goal_error"]["mean"]
        out[fid] = {
            "latent_spread": z,
            "latent_error": e,
            "latent_ratio": z / e,
            "c_goal_spread": g,
            "c_goal_error": ge,
            "c_goal_ratio": g / ge,
            "pass": bool(z / e > 1 and g / ge > 1),
        }
    return out


def latent_segments(encoder) -> dict[str, slice]:
    """Which latent dimensions each modality of an ``ObservationEncoder`` writes
    (:meth:`~tactic.models.encoders.ObservationEncoder.segments`)."""
    return encoder.segments()


def modality_variance(latents: torch.Tensor, segments: dict[str, slice]) -> dict:
    """Share of the latent's total variance each modality carries, and its width share.

    Args:
        latents: (T, d_z) latents of the observations of real episodes.
        segments: modality -> latent slice (:func:`latent_segments`).

    Returns:
        ``{modality: {"variance_share": .., "dims_share": ..}}``; a modality whose variance
        share is far below its width share barely moves with what the robot does.
    """
    var = latents.detach().double().var(0)  # (d_z,) over time
    total = float(var.sum())
    d = latents.shape[-1]
    return {
        name: {
            "variance_share": float(var[sl].sum()) / total if total > 0 else float("nan"),
            "dims_share": (sl.stop - sl.start) / d,
        }
        for name, sl in segments.items()
    }


def cost_influence(
    scores: Sequence[dict[str, torch.Tensor]],
    temperature: float,
    normalize: bool = True,
    fidelity: str = "full",
) -> dict:
    """Which cost term decides the planner's weighting, per recorded state.

    For each term k of the planner's total cost J (the discounted per-step terms, the
    terminal value and the cross-replan smoothing, which is what J holds beyond them), the
    MPPI weights of the candidates with J and with ``J - J_k`` are compared by their
    total-variation distance ``0.5 sum_j |w_j - w_j^(-k)|`` (0: the term changes nothing, 1:
    it moves all the weight). The term with the largest distance "decides" that state.

    Args:
        scores: per state, ``"<fidelity>/<term>" -> (N,)`` (:attr:`PlanningState.scores`).
        temperature, normalize: the planner's softmax (:func:`~tactic.planners.mppi.mppi_weights`).

    Returns:
        ``{term: {"tv": summarize(per-state TV), "decides": share of states}}`` and
        ``"states"``; ``smooth`` is J minus the other terms (0 without smoothing).
    """
    from tactic.planners.mppi import mppi_weights

    head = f"{fidelity}/"
    tv: dict[str, list[float]] = {}
    decides: dict[str, int] = {}
    n = 0
    for sc in scores:
        if head + "total" not in sc:
            continue
        total = sc[head + "total"].double()
        parts = {k[len(head):]: v.double() for k, v in sc.items()
                 if k.startswith(head) and k != head + "total"}  # fmt: skip
        parts["smooth"] = total - sum(parts.values())
        w = mppi_weights(total, temperature, normalize)
        dist = {}
        for term, c in parts.items():
            w_k = mppi_weights(total - c, temperature, normalize)
            dist[term] = 0.5 * float((w - w_k).abs().sum())
            tv.setdefault(term, []).append(dist[term])
        top = max(dist, key=dist.get)
        decides[top] = decides.get(top, 0) + 1
        n += 1
    out: dict = {"states": n}
    for term, values in tv.items():
        out[term] = {"tv": summarize(values), "decides": decides.get(term, 0) / max(n, 1)}
    return out


@torch.no_grad()
def weight_sweep(
    scores: Sequence[dict[str, torch.Tensor]],
    outcomes: Sequence[dict],
    grid: dict[str, Sequence[float]],
    temperature: float,
    normalize: bool = True,
    fidelity: str = "full",
    force_slack: float = 1.1,
) -> dict:
    """Offline tuning of cost-term weights on recorded states with replayed outcomes.

    Each grid point multiplies the named terms of J (``goal``, ``value``, ... as in
    :attr:`PlanningState.scores`, already weighted by the planner's current settings) by
    its factors: ``J' = J + sum_k (m_k - 1) J_k``. On the replayed candidates of each state
    the MPPI weights of J' give the planner's expected outcome; its *goal regret* is
    ``E_w[goal_dist] - min goal_dist`` (m: how far the weighted choice is from the best
    replayed candidate). The chosen point has the lowest mean regret among those whose
    expected peak force stays within ``force_slack`` times the current settings' (all
    factors 1), so a weight cannot buy reach with contact force.

    Only the replayed candidates enter the softmax: replay all of them (``--candidates``
    = the planner's N) for the planner's exact weighting.

    Returns:
        ``{"points": [{factors, goal_regret, regret_vs_current, max_force, spearman_goal}...],
        "current": ...,
        "best": ..., "uniform_regret": ..., "states": n}``.
    """
    import itertools

    from tactic.planners.mppi import mppi_weights

    head = f"{fidelity}/"
    names = list(grid)
    missing = [k for k in names if head + k not in scores[0]]
    if missing:
        known = sorted(k[len(head) :] for k in scores[0] if k.startswith(head))
        raise KeyError(f"no cost term {missing} to sweep; the planner's terms: {known}")
    states = []
    for sc, o in zip(scores, outcomes, strict=True):
        idx = o["idx"]
        states.append(
            (
                sc[head + "total"][idx].double(),
                {k: sc[head + k][idx].double() for k in names},
                torch.as_tensor(o["goal_dist"], dtype=torch.float64),
                torch.as_tensor(o["max_force"], dtype=torch.float64),
            )
        )
    uniform = float(np.mean([float(g.mean() - g.min()) for _, _, g, _ in states]))
    points, per_state = [], []
    for factors in itertools.product(*(grid[k] for k in names)):
        f = dict(zip(names, (float(x) for x in factors), strict=True))
        regret, force, rho = [], [], []
        for total, parts, goal, fmax in states:
            j = total + sum((f[k] - 1.0) * parts[k] for k in names)
            w = mppi_weights(j, temperature, normalize)
            regret.append(float(w @ goal - goal.min()))
            force.append(float(w @ fmax))
            rho.append(spearman(j.numpy(), goal.numpy()))
        points.append(
            {
                "factors": f,
                "goal_regret": summarize(regret),
                "max_force": float(np.mean(force)),
                "spearman_goal": summarize(rho),
            }
        )
        per_state.append(np.asarray(regret))
    current = (
        next(p for p in points if all(v == 1.0 for v in p["factors"].values()))
        if all(1.0 in grid[k] for k in names)
        else None
    )
    if current is not None:  # paired by state: negative = less regret than the current weights
        base = per_state[points.index(current)]
        for p, r in zip(points, per_state, strict=True):
            p["regret_vs_current"] = summarize(r - base)
    limit = force_slack * current["max_force"] if current else float("inf")
    allowed = [p for p in points if p["max_force"] <= limit] or points
    best = min(allowed, key=lambda p: p["goal_regret"]["mean"])
    return {
        "states": len(states),
        "replayed_per_state": int(np.mean([len(o["idx"]) for o in outcomes])),
        "force_slack": force_slack,
        "uniform_regret": uniform,
        "current": current,
        "best": best,
        "points": points,
    }


def bench_gates(
    controller: str = "tactic",
    task: str = "maze-v0",
    seeds: Sequence[int] = (0, 1, 2, 3),
    states: int = 200,
    candidates: int = 20,
    every: int = 2,
    image_size: int = 64,
    progress: bool = True,
    sweep: dict[str, Sequence[float]] | None = None,
    **controller_options,
) -> dict:
    """The gates of ``controller``'s model on ``task`` (see the module docstring).

    Args:
        controller: a registered controller (a learned one for the latent gates; a kinematic
            one gives the ranking signal of its own costs only).
        seeds: the episodes' seeds; ``states`` are split evenly over them.
        candidates: candidates per state replayed in the simulator (of the planner's N); 0
            replays none (no ranking signal; the sensitivity, errors and influence remain).
        every: record every ``every``-th control step.
        sweep: term -> weight factors for :func:`weight_sweep` (needs replayed candidates).
        controller_options: passed to :func:`~tactic.planners.controller.make_controller`
            (e.g. ``world_model=`` a checkpoint).
    """
    from tqdm import tqdm

    from tactic.envs import make
    from tactic.planners.controller import CONTROLLERS, make_controller

    images = CONTROLLERS[controller].uses_images
    env = make(task, seed=seeds[0], images=images, image_size=image_size)
    ctrl = make_controller(controller, task=env.task, **controller_options)
    per_seed = [states // len(seeds) + (i < states % len(seeds)) for i in range(len(seeds))]
    episodes, outcomes = [], []
    gen = torch.Generator().manual_seed(0)
    desc = "states recorded + replayed" if candidates else "states recorded"
    bar = tqdm(total=(2 if candidates else 1) * states, desc=desc, disable=not progress)
    for seed, n in zip(seeds, per_seed, strict=True):
        ep = record_states(env, ctrl, seed, n, every, progress=lambda: bar.update())
        # replayed before the next reset: the goal and the layout are this episode's
        if candidates:
            outcomes += replay_outcomes(env, ep, candidates, gen, progress=lambda: bar.update())
        bar.total -= (n - len(ep.states)) * (2 if candidates else 1)  # an early end records fewer
        episodes.append(ep)
    bar.close()
    recorded = [s for ep in episodes for s in ep.states]
    mppi = ctrl.mppi
    res: dict = {
        "controller": controller,
        "task": task,
        "seeds": list(seeds),
        "episodes_success": [ep.success for ep in episodes],
        "states": len(recorded),
        "candidates_per_state": mppi.cfg.n_particles,
        "replayed_per_state": min(candidates, mppi.cfg.n_particles),  # 0: no ranking
        "horizon": mppi.cfg.horizon,
        "every": every,
        "image_size": image_size,
        "influence": cost_influence(
            [s.scores for s in recorded], mppi.cfg.temperature, mppi.cfg.normalize_costs
        ),
    }
    if candidates:
        res["ranking"] = ranking_signal([s.scores for s in recorded], outcomes)
        if sweep:
            res["weight_sweep"] = weight_sweep(
                [s.scores for s in recorded],
                outcomes,
                sweep,
                mppi.cfg.temperature,
                mppi.cfg.normalize_costs,
            )
        res["outcome_spread"] = {
            k: float(np.mean([o[k].std() for o in outcomes])) for k in ("goal_dist", "max_force")
        }
    if is_latent(mppi.model):
        z = torch.stack([z for ep in episodes for z in ep.latents])  # (T, d_z)
        res["modality_variance"] = modality_variance(z, latent_segments(mppi.model.world.encoder))
        errors = horizon_errors(ctrl, episodes)
        res["errors"] = errors
        res["sensitivity"] = sensitivity(recorded, errors)
        for fid in ("full", "draft"):
            name = f"{fid}/goal"
            if name in res.get("ranking", {}):
                rho = res["ranking"][name]["goal_dist"]
                res.setdefault("ranking_gate", {})[fid] = {
                    "c_goal_vs_goal_dist": rho["mean"],
                    "ci95": rho.get("ci95"),
                    "pass": bool(rho.get("ci95", [float("nan")])[0] > 0),
                }
    env.close()
    return res
