"""Offline fit of the planner's contact spring ``F = k_spr * delta`` (paper App. E, c_active).

The planner predicts per-taxel normal force from the compression accumulated along the
contact normal over a kinematic rollout,

    dx_n(t+i)    = Jn(q_{t+i}) (q_{t+i} - q_{t+i-1}),        Jn u > 0 is separation,
    delta(t+i)   = max(0, delta(t+i-1) - dx_n(t+i)),          delta(t) = clip(F_t / k_spr),
    F_hat(t+i)   = k_spr * delta(t+i),

with the normal frozen at time t and the Jacobian re-evaluated at each predicted q. This
module recovers ``k_spr`` (N/m) from trajectories in exactly that model: for one taxel, from
its contact onset (first step with F > ``f_min``), the compression is accumulated from 0 with
the normal frozen at onset and the Jacobian at each recorded q, and

    F(t+i) - F(onset) = k_spr * delta(t+i)

is fit by least squares through the origin. Subtracting the onset force is what makes the
number consistent with the planner, which starts a rollout at ``delta = F_t / k_spr`` and
therefore predicts ``F_t + k_spr * (accumulated compression)``.

The simulated calibration (:func:`simulate_pushes`) presses one pad of the arm into a single
Maze pole at a slow, constant normal speed; :func:`fit_from_pushes` ties the two together.

Examples:
    >>> import numpy as np
    >>> d = np.linspace(0.0, 0.02, 50)
    >>> round(fit_spring_stiffness(d, 400.0 * d)["k_spr"], 6)
    400.0
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import torch
from tensordict import TensorDict
from tqdm import tqdm

from tactic import keys
from tactic.robots import Robot

log = logging.getLogger(__name__)

_D = math.pi / 180


# ---------------------------------------------------------------------------- pure math
def accumulate_compression(dx_n: torch.Tensor, delta0: torch.Tensor | float = 0.0) -> torch.Tensor:
    """Clamped compression ``delta_i = max(0, delta_{i-1} - dx_i)`` along the last dimension.

    Evaluated without a time loop through Lindley's closed form: with ``S_i = -sum_{l<=i} dx_l``,
    ``delta_i = S_i - min(-delta0, min_{l<=i} S_l)``.

    Args:
        dx_n: (..., T) normal displacements per step, m (positive = separation).
        delta0: (...) or scalar compression before the first step, m (>= 0).

    Returns:
        (..., T) compression after each step, m, >= 0.
    """
    s = -torch.cumsum(dx_n, dim=-1)
    d0 = torch.as_tensor(delta0, dtype=dx_n.dtype, device=dx_n.device)
    floor = torch.minimum(torch.cummin(s, dim=-1).values, -d0.unsqueeze(-1))
    return (s - floor).clamp_min(0.0)  # clamp only removes round-off


def fit_spring_stiffness(
    compression: np.ndarray,
    force: np.ndarray,
    through_origin: bool = True,
    force_offset: np.ndarray | float = 0.0,
    f_threshold: float = 0.5,
) -> dict:
    """Least-squares spring ``force = force_offset + k_spr * compression (+ intercept)``.

    Only samples in contact are used: raw ``force > f_threshold`` and ``compression > 0``.

    Args:
        compression: (S,) compression per sample, m.
        force: (S,) measured normal force per sample, N.
        through_origin: fit ``y = k delta`` (the planner's model); else ``y = k delta + b``.
        force_offset: (S,) or scalar force subtracted before fitting, N (e.g. the force at
            contact onset, where the compression is counted from).
        f_threshold: N, samples at or below this force are not in contact.

    Returns:
        ``k_spr`` (N/m), ``intercept`` (N, 0 through the origin), ``rms`` residual (N),
        ``r2`` (1 - SS_res / SS_tot about the mean of the fitted force; may be negative for a
        bad fit through the origin), ``n`` samples used.
    """
    d = np.asarray(compression, dtype=np.float64).reshape(-1)
    f = np.asarray(force, dtype=np.float64).reshape(-1)
    off = np.broadcast_to(np.asarray(force_offset, dtype=np.float64), f.shape)
    if d.shape != f.shape:
        raise ValueError(f"compression {d.shape} and force {f.shape} must match")
    keep = (f > f_threshold) & (d > 0) & np.isfinite(d) & np.isfinite(f)
    n = int(keep.sum())
    if n < 2:
        raise ValueError(f"need at least 2 samples in contact to fit a spring, got {n}")
    x, y = d[keep], f[keep] - off[keep]
    A = x[:, None] if through_origin else np.column_stack([x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    ss_tot = float(((y - y.mean()) ** 2).sum())
    return {
        "k_spr": float(coef[0]),
        "intercept": 0.0 if through_origin else float(coef[1]),
        "rms": float(np.sqrt((res**2).mean())),
        "r2": float(1.0 - (res**2).sum() / ss_tot) if ss_tot > 0 else float("nan"),
        "n": n,
    }


def contact_onset(force: np.ndarray, f_min: float = 2.0) -> int | None:
    """First index with ``force > f_min`` (N) in a (T,) force trace, or None if never."""
    hit = np.flatnonzero(np.asarray(force) > f_min)
    return int(hit[0]) if len(hit) else None


def compression_from_trajectory(
    q: np.ndarray | torch.Tensor,
    onset: int,
    Jn: np.ndarray | torch.Tensor | None = None,
    robot: Robot | None = None,
    taxel: int | None = None,
) -> np.ndarray:
    """Compression of one taxel along its normal frozen at contact onset, as the planner does.

    ``delta`` is 0 up to and including ``onset``; after it,
    ``delta_i = max(0, delta_{i-1} - Jn_i (q_i - q_{i-1}))``, where ``Jn_i`` is the normal
    Jacobian row at the new configuration ``q_i`` (paper Eq. normal_disp).

    Args:
        q: (T, n) joint positions, rad.
        onset: step index of contact onset (e.g. :func:`contact_onset` of the taxel's force).
        Jn: optional (T, n) normal Jacobian rows, m/rad (row i used for step i-1 -> i); when
            None they are computed with ``robot`` for ``taxel`` in float64: the normal is the
            negated outward pad normal at ``q[onset]`` (frozen), the Jacobian is evaluated at
            each ``q_i``.
        robot: kinematics, required when ``Jn`` is None.
        taxel: taxel index, required when ``Jn`` is None.

    Returns:
        (T,) compression, m.
    """
    q = torch.as_tensor(np.asarray(q), dtype=torch.float64)
    T = q.shape[0]
    if not 0 <= onset < T:
        raise ValueError(f"onset {onset} outside the trajectory of {T} steps")
    if Jn is None:
        if robot is None or taxel is None:
            raise ValueError("give either Jn rows or the robot and taxel to compute them")
        idx = [taxel]
        _, n_out = robot.taxel_poses(q[onset], idx)  # (1, 3)
        normals = (-n_out).expand(T - onset, 1, 3)
        Jn = robot.normal_jacobians(q[onset:], idx, normals=normals)[:, 0]  # (T - onset, n)
        Jn = torch.cat([torch.zeros(onset, q.shape[1], dtype=torch.float64), Jn])
    Jn = torch.as_tensor(np.asarray(Jn), dtype=torch.float64)
    if Jn.shape != q.shape:
        raise ValueError(f"Jn {tuple(Jn.shape)} must match q {tuple(q.shape)}")
    dx = (Jn[onset + 1 :] * (q[onset + 1 :] - q[onset:-1])).sum(-1)  # (T - onset - 1,)
    delta = torch.zeros(T, dtype=torch.float64)
    delta[onset + 1 :] = accumulate_compression(dx)
    return delta.numpy()


# ---------------------------------------------------------------------------- simulation
@dataclass
class PushConfig:
    """Simulated calibration pushes of one pad into one Maze pole."""

    speed: float = 0.03  # m/s, commanded taxel speed into the pole along its normal
    u_max: float = 0.1  # rad/s, largest joint speed of the push command
    gap: float = 0.003  # m, initial clearance between the arm and the pole surface
    duration: float = 2.0  # s, length of each push (reaches ~5-10 N against the pole spring)
    f_min: float = 2.0  # N, f_min: contact onset threshold
    settle: float = 0.1  # s, zero command before the push (controller at rest)
    max_normal_z: float = 0.5  # |vertical component| of a usable pad normal (poles are vertical)
    z_range: tuple[float, float] = (0.1, 0.65)  # m, pad heights the pole can be touched at
    min_jn: float = 0.2  # m/rad, smallest |Jn| (the push stays slow in joint space)
    min_base_dist: float = 0.2  # m, pole base at least this far from the arm's base axis
    config_spread: float = 15 * _D  # rad, per-joint jitter of the push configuration
    max_tries: int = 50  # scenario draws per push before giving up


def _push_config(env, rng: np.random.Generator, cfg: PushConfig) -> np.ndarray:
    """A configuration between the Maze start and goal postures, jittered, within limits."""
    a, b = np.asarray(env.cfg.q_start_nominal), np.asarray(env.cfg.q_goal_nominal)
    q = a + rng.uniform(0, 1) * (b - a) + rng.uniform(-1, 1, len(a)) * cfg.config_spread
    return np.clip(q, env.robot.q_min.numpy(), env.robot.q_max.numpy())


def _arm_touches_scene(env) -> bool:
    robot = env.skin.is_robot
    m, d = env.model, env.data
    for c in d.contact[: d.ncon]:
        r1, r2 = robot[m.geom_bodyid[c.geom1]], robot[m.geom_bodyid[c.geom2]]
        if r1 != r2:
            return True
    return False


def _touching_base(env, parked, p_xy, nh, k, probes=(0.001, 0.01)):
    """Pole-0 base where the pole just touches the arm moving in along ``-nh`` toward pad k.

    Bisects the pole offset along the pad's horizontal normal between clear (pad 6 cm away)
    and deep; returns the touching base (3,) only if presses ``probes`` (m) deep are sensed by
    pad ``k`` alone (no other pad, nothing unsensed), else None.
    """
    r = env.cfg.scene.pole_radius

    def place(s: float) -> np.ndarray:
        bases = parked.copy()
        bases[0, :2] = p_xy + nh * s
        env.place_poles(bases)
        mujoco.mj_forward(env.model, env.data)
        return bases[0].copy()

    lo, hi = r - 0.02, r + 0.06  # offsets of the pole axis from the pad centre, m
    place(hi)
    if _arm_touches_scene(env):
        return None
    place(lo)
    if not _arm_touches_scene(env):
        return None
    for _ in range(20):  # to ~0.1 mm
        mid = 0.5 * (lo + hi)
        place(mid)
        lo, hi = (mid, hi) if _arm_touches_scene(env) else (lo, mid)
    for probe in probes:
        place(hi - probe)
        f = env.skin.contact_forces(env.model, env.data)
        if f[k] <= 0 or f.sum() - f[k] > 0 or env.skin.unsensed > 0:
            return None
    return place(hi)


def _setup_push(env, rng: np.random.Generator, cfg: PushConfig, group: str | None = None):
    """Draw a configuration and a pad, place pole 0 in front of it; None if unusable.

    With ``group``, only pads of that mount are tried.
    """
    robot, ix = env.robot, env.ix
    n_poles = len(ix.pole_mocap)
    mujoco.mj_resetData(env.model, env.data)
    parked = env.parking(np.arange(n_poles))
    env.place_poles(parked)
    q0 = _push_config(env, rng, cfg)
    env.set_arm(q0)
    if _arm_touches_scene(env):
        return None
    qt = torch.as_tensor(q0, dtype=torch.float64)
    p, n_out = robot.taxel_poses(qt)  # (N_s, 3) each
    jn = robot.normal_jacobians(qt).norm(dim=-1)  # (N_s,)
    p, n_out, jn = p.numpy(), n_out.numpy(), jn.numpy()
    nh = n_out[:, :2] / np.maximum(np.linalg.norm(n_out[:, :2], axis=1, keepdims=True), 1e-9)
    ok = (
        (np.abs(n_out[:, 2]) < cfg.max_normal_z)
        & (p[:, 2] > cfg.z_range[0])
        & (p[:, 2] < cfg.z_range[1])
        & (jn > cfg.min_jn)
    )
    if group is not None:
        ok &= np.asarray(robot.layout.groups) == group
    for k in rng.permutation(np.flatnonzero(ok)):
        base = _touching_base(env, parked, p[k, :2], nh[k], k)
        if base is None:
            continue
        base[:2] += nh[k] * cfg.gap
        if np.linalg.norm(base[:2]) < cfg.min_base_dist:
            continue
        bases = parked.copy()
        bases[0] = base
        env.place_poles(bases)
        mujoco.mj_forward(env.model, env.data)
        if not _arm_touches_scene(env):
            return q0, int(k), base
    return None


def simulate_pushes(
    n_pushes: int,
    seed: int = 0,
    cfg: PushConfig | None = None,
    env=None,
    progress: bool = False,
) -> dict[str, np.ndarray]:
    """Press one pad into one spring-hinged Maze pole per push, at a slow constant normal speed.

    Per push (deterministic in ``seed`` and the push index): a configuration between the
    Maze start and goal postures is drawn, all poles but one are parked, the remaining pole is
    placed ``gap`` in front of a pad whose normal is near horizontal (of each mount in turn:
    upper arm, forearm, wrist 1, wrist 2), and the joint velocity
    ``u = -speed * Jn^T / |Jn|^2`` (the minimum-norm command moving the pad into the pole at
    ``speed`` along the normal frozen at the start, capped at ``u_max``) is sent at the
    control rate for ``duration`` seconds, after ``settle`` seconds at rest.

    Args:
        n_pushes: pushes to simulate.
        seed: scenario seed.
        cfg: push parameters.
        env: a Maze environment to reuse (``make("maze-v0", images=False)`` when None: the
            22-pad hardware skin the shipped k_spr was fitted for).
        progress: show a progress bar over the pushes.

    Returns:
        Arrays over P pushes and T + 1 recorded states (index 0 before the first command):
        ``q`` (P, T+1, n) measured joint positions in rad (float64 from the simulator),
        ``q_cmd`` (P, T+1, n) the integrated command (the planner's kinematic rollout),
        ``u`` (P, T, n) commands in rad/s, ``force`` (P, T+1, N_s) skin readings in N,
        ``unsensed`` (P, T+1) contact force outside every pad in N, ``taxel`` (P,) the pad the
        pole was placed in front of, ``pole`` (P, 3) pole base position in m, ``height``
        (P,) height of that pad's centre at the start in m, ``dt`` () control period in s.

    Raises:
        RuntimeError: when no usable scenario is found within ``max_tries`` draws.
    """
    from tactic.envs import make

    cfg = cfg or PushConfig()
    env = env or make("maze-v0", seed=seed, images=False)
    env.reset()
    robot, ix, dt = env.robot, env.ix, env.cfg.control_dt
    T = round(cfg.duration / dt)
    out = {k: [] for k in ("q", "q_cmd", "u", "force", "unsensed", "taxel", "pole", "height")}
    mounts = list(dict.fromkeys(robot.layout.groups))
    for i in tqdm(range(n_pushes), desc="pushes", disable=not progress):
        rng = np.random.default_rng([seed, i])
        for attempt in range(cfg.max_tries):
            # the mounts in turn; any mount after half the draws failed for this one
            group = mounts[i % len(mounts)] if attempt < cfg.max_tries // 2 else None
            setup = _setup_push(env, rng, cfg, group)
            if setup is not None:
                break
        else:
            raise RuntimeError(f"push {i}: no usable configuration in {cfg.max_tries} draws")
        q0, k, base = setup
        env.begin_episode(q0, rng)
        zero = TensorDict({keys.ACTION: torch.zeros(robot.n_dof)}, batch_size=[])
        for _ in range(round(cfg.settle / dt)):
            env.step(zero)
        q = env.data.qpos[ix.robot_qpos].copy()
        qt = torch.as_tensor(q)
        p_k, n_out = robot.taxel_poses(qt, [k])  # (1, 3) each
        normal = -n_out  # contact normal (away from the pole), frozen for the push
        height = float(p_k[0, 2])
        qs, qc, us = [q], [q.copy()], []
        fs, un = [env.skin.read(env.model, env.data)], [env.skin.unsensed]
        for _ in range(T):
            jn = robot.normal_jacobians(torch.as_tensor(q), [k], normals=normal)[0].numpy()
            u = -cfg.speed * jn / (jn @ jn)
            u *= min(1.0, cfg.u_max / np.abs(u).max())
            td = env.step(TensorDict({keys.ACTION: torch.as_tensor(u, dtype=torch.float32)}, []))
            q = env.data.qpos[ix.robot_qpos].copy()
            qs.append(q)
            qc.append(qc[-1] + dt * u.astype(np.float32).astype(np.float64))
            us.append(u)
            fs.append(td.get(keys.nxt(keys.TACTILE)).numpy().astype(np.float64))
            un.append(float(td.get(keys.nxt(keys.UNSENSED_FORCE))))
        for name, v in (
            ("q", qs), ("q_cmd", qc), ("u", us), ("force", fs), ("unsensed", un),
            ("taxel", k), ("pole", base), ("height", height),
        ):  # fmt: skip
            out[name].append(np.asarray(v))
    res = {name: np.stack(v) for name, v in out.items()}
    res["dt"] = np.asarray(dt)
    return res


# ---------------------------------------------------------------------------- fit
def push_samples(
    pushes: dict[str, np.ndarray],
    robot: Robot,
    f_min: float = 2.0,
    q_key: str = "q",
    f_leak: float = 0.1,
) -> dict[str, np.ndarray]:
    """Per-sample compression and force of every push, on the pad that read the most force.

    Args:
        pushes: output of :func:`simulate_pushes` (or recorded data with the same keys).
        robot: kinematics of the arm.
        f_min: N, contact onset threshold.
        q_key: ``"q"`` (measured joints) or ``"q_cmd"`` (integrated command).
        f_leak: N, a push's samples end at the first step (after onset) where more than this
            much contact force is read by other pads or lands outside every pad.

    Returns:
        ``compression`` (S,) m, ``force`` (S,) N, ``offset`` (S,) force at onset N, ``push``
        (S,) push index, and per push ``pad`` (P,) (-1: no contact) and ``onset`` (P,).
    """
    comp, force, off, push, pads, onsets = [], [], [], [], [], []
    for p in range(len(pushes[q_key])):
        f_all = pushes["force"][p]  # (T+1, N_s)
        k = int(np.argmax(f_all.max(0)))
        t0 = contact_onset(f_all[:, k], f_min)
        pads.append(k if t0 is not None else -1)
        onsets.append(t0 if t0 is not None else -1)
        if t0 is None:
            continue
        # the pad's reading is the contact force only while no force lands elsewhere: end the
        # window where the contact slides off the pad (onto another pad or bare link)
        elsewhere = f_all.sum(1) - f_all[:, k]
        if "unsensed" in pushes:
            elsewhere = elsewhere + pushes["unsensed"][p]
        bad = np.flatnonzero(elsewhere[t0:] > f_leak)
        end = t0 + int(bad[0]) if len(bad) else len(f_all)
        d = compression_from_trajectory(pushes[q_key][p][:end], t0, robot=robot, taxel=k)
        comp.append(d[t0 + 1 :])
        force.append(f_all[t0 + 1 : end, k])
        off.append(np.full(end - t0 - 1, f_all[t0, k]))
        push.append(np.full(end - t0 - 1, p))
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    return {
        "compression": cat(comp),
        "force": cat(force),
        "offset": cat(off),
        "push": cat(push).astype(int),
        "pad": np.asarray(pads),
        "onset": np.asarray(onsets),
    }


def fit_from_pushes(
    pushes: dict[str, np.ndarray] | None = None,
    n_pushes: int = 24,
    seed: int = 0,
    robot: Robot | None = None,
    f_min: float = 2.0,
    plot_path: str | Path | None = None,
    cfg: PushConfig | None = None,
    progress: bool = False,
) -> dict:
    """Fit ``k_spr`` on simulated (or given) pushes; optionally plot force vs compression.

    Args:
        pushes: output of :func:`simulate_pushes`; simulated with ``n_pushes``/``seed``/``cfg``
            when None.
        robot: kinematics (``load_robot()``, the default robot, when None).
        f_min: N, contact onset threshold.
        plot_path: where to save a PNG of ``F - F_onset`` vs compression with the fit.

    Returns:
        ``k_spr`` (N/m, from measured joints), ``rms`` (N), ``r2``, ``n`` samples,
        ``n_pushes`` with contact, ``pads`` used per push, ``k_per_push`` (N/m),
        ``height_per_push`` (m), ``k_spr_commanded`` / ``rms_commanded`` / ``r2_commanded``
        (the same fit with the compression of the integrated command, i.e. including the
        arm's impedance), ``intercept_free`` (slope and intercept of the affine fit) and
        ``kappa_over_h2`` (N m, the least-squares ``kappa`` of ``k_per_push = kappa / h^2``).
    """
    from tactic.robots import load_robot

    robot = robot or load_robot()
    if pushes is None:
        pushes = simulate_pushes(n_pushes, seed, cfg, progress=progress)
    s = push_samples(pushes, robot, f_min, "q")
    if not len(s["force"]):
        raise RuntimeError("no push reached the onset force; nothing to fit")
    fit = fit_spring_stiffness(s["compression"], s["force"], force_offset=s["offset"])
    affine = fit_spring_stiffness(
        s["compression"], s["force"], through_origin=False, force_offset=s["offset"]
    )
    sc = push_samples(pushes, robot, f_min, "q_cmd")
    cmd = fit_spring_stiffness(sc["compression"], sc["force"], force_offset=sc["offset"])
    used = np.flatnonzero(s["pad"] >= 0)
    k_per, h_per = [], []  # per push: the height dependence of the pole's spring
    for p in used:
        m = s["push"] == p
        try:
            one = fit_spring_stiffness(
                s["compression"][m], s["force"][m], force_offset=s["offset"][m]
            )
            k_per.append(one["k_spr"])
        except ValueError:  # too few samples in contact in this push
            k_per.append(float("nan"))
        h_per.append(float(pushes["height"][p]))
    k_arr, h_arr = np.asarray(k_per), np.asarray(h_per)
    fin = np.isfinite(k_arr)
    # a hinged pole of torsional stiffness kappa touched at height h: k = kappa / h^2
    x = 1.0 / h_arr[fin] ** 2
    kappa = float((k_arr[fin] * x).sum() / (x * x).sum()) if fin.any() else float("nan")
    result = {
        "k_spr": fit["k_spr"],
        "rms": fit["rms"],
        "r2": fit["r2"],
        "n": fit["n"],
        "n_pushes": int(len(used)),
        "n_pushes_total": int(len(s["pad"])),
        "pads": [int(k) for k in s["pad"][used]],
        "intended_pads": [int(k) for k in np.asarray(pushes["taxel"])[used]],
        "k_per_push": k_per,
        "height_per_push": h_per,
        "k_spr_commanded": cmd["k_spr"],
        "rms_commanded": cmd["rms"],
        "r2_commanded": cmd["r2"],
        "intercept_free": {"k_spr": affine["k_spr"], "intercept": affine["intercept"]},
        "kappa_over_h2": kappa,
        "f_min": f_min,
    }
    if plot_path is not None:
        plot_fit(s, result, plot_path, pushes["height"])
    return result


def plot_fit(
    samples: dict, result: dict, path: str | Path, heights: np.ndarray | None = None
) -> Path:
    """Scatter ``F - F_onset`` vs compression (mm) with the fitted line; saves a PNG.

    Args:
        samples: output of :func:`push_samples`.
        result: output of :func:`fit_from_pushes` (``k_spr``, ``r2``, counts).
        path: PNG path (parents are created).
        heights: optional (P,) contact height per push, m, used to colour the points.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tactic.viz import save_figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    d_mm = samples["compression"] * 1e3
    y = samples["force"] - samples["offset"]
    fig, ax = plt.subplots(figsize=(5.5, 4.0), dpi=120)
    if heights is not None:
        sc = ax.scatter(d_mm, y, s=6, c=np.asarray(heights)[samples["push"]], cmap="viridis")
        fig.colorbar(sc, ax=ax, label="pad height at the push start (m)")
    else:
        ax.scatter(d_mm, y, s=6)
    x = np.linspace(0, max(float(d_mm.max()), 1e-3), 50)
    ax.plot(x, result["k_spr"] * x * 1e-3, "k-", lw=1.5,
            label=f"k_spr = {result['k_spr']:.0f} N/m (R² {result['r2']:.2f})")  # fmt: skip
    ax.set_xlabel("compression along the onset normal δ (mm)")
    ax.set_ylabel("F − F_onset (N)")
    ax.set_title(f"Maze pushes: {result['n_pushes']} pushes, {result['n']} samples")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path, dpi=None)


__all__ = [
    "PushConfig",
    "accumulate_compression",
    "compression_from_trajectory",
    "contact_onset",
    "fit_from_pushes",
    "fit_spring_stiffness",
    "plot_fit",
    "push_samples",
    "simulate_pushes",
]
