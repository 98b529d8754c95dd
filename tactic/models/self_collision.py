"""Training data and training of the learned self-collision distance (paper App. E).

The network, its planner cost and its loader live in :mod:`tactic.planners.collision`; this
module labels configurations with MuJoCo and fits the network.

Ground truth comes from MuJoCo's own distance queries on robosuite's Kinova3 collision hulls
(MuJoCo collides the convex hull of each link mesh). A robot-only model is compiled once in
which the link collision geoms may collide with each other (robosuite ships them with
``conaffinity=0``); for each configuration the label is the minimum, over all pairs of
collision geoms on links that are *not* adjacent in the chain, of ``mj_geomDistance`` (metres,
negative = penetration, capped at ``distmax``). Adjacent links (parent-child, which includes
the fixed base vs the shoulder) overlap at their joints by construction and are skipped; the
fixed base (``fixed_base_link``) is checked against every other link. The hulls are larger
than the real links, so the labels are conservative.

MuJoCo 3.3.x bug: for convex-mesh pairs ``mj_geomDistance`` (native CCD) sometimes returns
exactly ``0.0`` for pairs that are millimetres to centimetres apart
(google-deepmind/mujoco#3383). On this arm it hits ~2% of the pair queries closer than
``distmax``, i.e. ~8% of uniformly sampled configurations; raising ``ccd_iterations`` does not
help, and the libccd path (``mjDSBL_NATIVECCD``) reports false penetrations instead. An exact
``0.0`` is therefore re-evaluated with :func:`support_signed_distance`, the support-function
duality formula on the same hulls (it matches ``mj_geomDistance`` to ~1e-5 m elsewhere).

Training regresses the signed distance in metres on targets clipped to ``TARGET_CLIP``
(:func:`fit_self_collision`); :func:`train_self_collision` labels, fits, evaluates and
writes the checkpoint (``scripts/train_self_collision.py`` is its command line).
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
import torch

from tactic.planners.collision import (
    CHECKPOINT_VERSION,
    FEATURES,
    SelfCollisionConfig,
    SelfCollisionNet,
)
from tactic.robots import Robot

log = logging.getLogger(__name__)

DISTMAX = 0.1  # m, distances are capped here (mj_geomDistance's distmax)
TARGET_CLIP = (-0.05, 0.1)  # m, training targets are clipped to this range


# ------------------------------------------------------------------ ground truth
@dataclass(frozen=True)
class SelfCollisionModel:
    """Robot-only MuJoCo model for self-distance queries (build with :func:`collision_model`).

    Attributes:
        model: compiled model holding only the collision geoms, all mutually collidable.
        qpos_adr: (n,) qpos addresses of the robot's joints, in ``Robot.joint_names`` order.
        pairs: (P, 2) geom ids of the checked (non-adjacent) pairs.
        pair_names: the same pairs by geom name.
        hulls: per geom id, (V, 3) convex-hull vertices in the geom frame, m.
        q_low, q_high: (n,) sampling bounds, rad: the joint range, [-pi, pi] if unlimited.
    """

    model: mujoco.MjModel
    qpos_adr: np.ndarray
    pairs: np.ndarray
    pair_names: tuple[tuple[str, str], ...]
    hulls: tuple[np.ndarray, ...]
    q_low: np.ndarray
    q_high: np.ndarray


def _rigid_link(model: mujoco.MjModel, body: int) -> int:
    """The body that carries ``body`` rigidly: itself if it has a joint, else its parent's."""
    while model.body_jntnum[body] == 0 and model.body_parentid[body] != 0:
        body = int(model.body_parentid[body])
    return body


@functools.lru_cache(maxsize=4)
def _collision_model(xml_path: str, joint_names: tuple[str, ...]) -> SelfCollisionModel:
    from scipy.spatial import ConvexHull

    spec = mujoco.MjSpec.from_file(xml_path)
    for geom in list(spec.geoms):
        if geom.contype == 0 and geom.conaffinity == 0:
            spec.delete(geom)  # visual-only mesh
        else:
            geom.contype, geom.conaffinity, geom.margin, geom.gap = 1, 1, 0.0, 0.0
    model = spec.compile()
    links = [_rigid_link(model, int(b)) for b in model.geom_bodyid]

    def parent_link(link: int) -> int:
        return _rigid_link(model, int(model.body_parentid[link])) if link else 0

    pairs = []
    for a in range(model.ngeom):
        for b in range(a + 1, model.ngeom):
            la, lb = links[a], links[b]
            if la == lb or parent_link(la) == lb or parent_link(lb) == la:
                continue  # same or adjacent links: always touching at the joint
            pairs.append((a, b))
    hulls = []
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            raise ValueError(f"{xml_path}: collision geom {model.geom(g).name!r} is not a mesh")
        mesh = model.geom_dataid[g]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        v = model.mesh_vert[start : start + count].astype(np.float64)
        hulls.append(v[ConvexHull(v).vertices])
    jids = [model.joint(name).id for name in joint_names]
    limited = model.jnt_limited[jids].astype(bool)
    rng = model.jnt_range[jids]
    return SelfCollisionModel(
        model=model,
        qpos_adr=model.jnt_qposadr[jids].copy(),
        pairs=np.array(pairs, dtype=np.int64),
        pair_names=tuple((model.geom(a).name, model.geom(b).name) for a, b in pairs),
        hulls=tuple(hulls),
        q_low=np.where(limited, rng[:, 0], -math.pi),
        q_high=np.where(limited, rng[:, 1], math.pi),
    )


def collision_model(robot: Robot) -> SelfCollisionModel:
    """The cached robot-only distance model of ``robot`` (compiled on first use)."""
    return _collision_model(str(robot.xml_path), tuple(robot.joint_names))


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n, dtype=np.float64) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), math.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


_SPHERE_COARSE = _fibonacci_sphere(200)
_SPHERE = _fibonacci_sphere(2000)


def support_signed_distance(
    va: np.ndarray, vb: np.ndarray, iters: int = 40, upper: float = math.inf
) -> float:
    """Signed distance between the convex hulls of two point sets (V, 3), m.

    For convex sets ``sd(A, B) = max_{|n|=1} (min_b n.b - max_a n.a)``: the distance when they
    are apart, minus the penetration depth when they overlap. Every direction gives a lower
    bound; the maximum is searched over 200, then 2000 Fibonacci directions, then refined
    locally (agrees with ``mj_geomDistance`` to ~1e-5 m). The result never exceeds the true
    value. Once a lower bound reaches ``upper`` that bound is returned (the caller only needs
    to know the distance is at least ``upper``).
    """

    def gap(n: np.ndarray) -> np.ndarray:  # (K, 3) directions -> (K,) lower bounds
        return (vb @ n.T).min(0) - (va @ n.T).max(0)

    best, n = -math.inf, None
    for sphere in (_SPHERE_COARSE, _SPHERE):
        values = gap(sphere)
        k = int(values.argmax())
        if values[k] > best:
            best, n = float(values[k]), sphere[k]
        if best >= upper:
            return best
    rng, step = np.random.default_rng(0), 0.05
    for _ in range(iters):
        cand = n + step * rng.standard_normal((64, 3))
        cand /= np.linalg.norm(cand, axis=1, keepdims=True)
        values = gap(cand)
        k = int(values.argmax())
        if values[k] > best:
            best, n = float(values[k]), cand[k]
        else:
            step *= 0.6
    return best


def _distances(
    robot: Robot, q: np.ndarray, distmax: float, progress: bool, reduce_min: bool
) -> np.ndarray:
    cm = collision_model(robot)
    q = np.asarray(q, dtype=np.float64).reshape(-1, len(cm.qpos_adr))
    model, data = cm.model, mujoco.MjData(cm.model)
    pairs = cm.pairs.tolist()  # python ints: faster calls into the bindings
    out = np.empty((len(q), len(pairs)))
    rows = range(len(q))
    if progress:
        from tqdm import tqdm

        rows = tqdm(rows, desc="mj_geomDistance", unit="cfg", mininterval=1.0)
    for i in rows:
        data.qpos[cm.qpos_adr] = q[i]
        mujoco.mj_kinematics(model, data)
        for k, (a, b) in enumerate(pairs):
            out[i, k] = mujoco.mj_geomDistance(model, data, a, b, distmax, None)
        failed = np.flatnonzero(out[i] == 0.0)  # MuJoCo 3.3 CCD failure, see module docstring
        if len(failed) == 0:
            continue
        upper = distmax
        if reduce_min:  # only the minimum is wanted: a pair above the others' minimum can't be it
            ok = out[i] != 0.0
            upper = min(distmax, float(out[i, ok].min())) if ok.any() else distmax
        for k in failed:
            a, b = pairs[k]
            va = data.geom_xpos[a] + cm.hulls[a] @ data.geom_xmat[a].reshape(3, 3).T
            vb = data.geom_xpos[b] + cm.hulls[b] @ data.geom_xmat[b].reshape(3, 3).T
            out[i, k] = min(support_signed_distance(va, vb, upper=upper), distmax)
            if reduce_min:
                upper = min(upper, out[i, k])
    return out.min(axis=1) if reduce_min else out


def pair_distances(
    robot: Robot, q: np.ndarray, distmax: float = DISTMAX, progress: bool = False
) -> np.ndarray:
    """Signed distances (B, P) of the checked geom pairs (``collision_model(robot).pairs``), m.

    Args:
        robot: the arm (its MJCF and joint order are used).
        q: (B, n) joint positions, rad.
        distmax: distances at or above this are returned as ``distmax``.
        progress: show a progress bar.
    """
    return _distances(robot, q, distmax, progress, reduce_min=False)


def self_collision_labels(
    robot: Robot,
    q: np.ndarray,
    margin: float = 0.0,
    distmax: float = DISTMAX,
    progress: bool = False,
) -> np.ndarray:
    """Minimum signed self-distance (B,) of each configuration minus ``margin``, m.

    With ``margin = 0``, negative means the collision hulls of two non-adjacent links (or of a
    link and the fixed base) overlap; with ``margin > 0``, negative means closer than
    ``margin``. Values are capped at ``distmax - margin``.

    Args:
        robot: the arm.
        q: (B, n) joint positions, rad.
        progress: show a progress bar.
    """
    return _distances(robot, q, distmax, progress, reduce_min=True) - margin


# --------------------------------------------------------------------- training
def sample_configurations(cm: SelfCollisionModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, n_joints) configurations uniform within the sampling bounds, rad."""
    return rng.uniform(cm.q_low, cm.q_high, size=(n, len(cm.q_low)))


def _perturb(
    cm: SelfCollisionModel, seeds: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """(n, n_joints) configurations near ``seeds`` (S, n_joints): Gaussian steps of 0.02-0.3 rad."""
    base = seeds[rng.integers(0, len(seeds), n)]
    scale = np.exp(rng.uniform(math.log(0.02), math.log(0.3), (n, 1)))
    q = base + scale * rng.standard_normal(base.shape)
    return np.clip(q, cm.q_low, cm.q_high)


def collision_metrics(pred: np.ndarray, true: np.ndarray, margin: float = 0.02) -> dict[str, float]:
    """Scores of predicted vs true distances (B,) m: the decision ``distance < 0`` and MAE.

    ``recall_at_margin`` is the share of true collisions predicted closer than ``margin`` (m),
    i.e. penalised by :func:`self_collision_cost` with that margin.
    """
    p, t = pred < 0, true < 0
    tp = float((p & t).sum())
    return {
        "accuracy": float((p == t).mean()),
        "precision": tp / max(float(p.sum()), 1.0),
        "recall": tp / max(float(t.sum()), 1.0),
        "recall_at_margin": float((pred[t] < margin).sum()) / max(float(t.sum()), 1.0),
        "mae_m": float(np.abs(pred - true).mean()),
        "positive_rate": float(t.mean()),
        "n": int(len(t)),
    }


@dataclass
class FitConfig:
    """Optimisation of :func:`fit_self_collision` (defaults: the shipped checkpoint)."""

    epochs: int = 60
    batch_size: int = 1024
    lr: float = 1e-2  # AdamW peak learning rate (one-cycle schedule)
    weight_decay: float = 1e-4
    boundary_weight: float = 4.0  # extra loss weight on targets within ~1 cm of contact
    huber_beta: float = 0.1  # smooth-L1 transition, in units of ``out_scale``


def label_dataset(
    robot: Robot,
    n_samples: int,
    seed: int = 0,
    uniform_fraction: float = 0.5,
    boundary_band: float = 0.02,
) -> dict[str, np.ndarray]:
    """Sample and label configurations for training.

    ``uniform_fraction`` of the samples are uniform within the joint limits (continuous joints
    in [-pi, pi]); the rest perturb uniform ones whose clearance is below ``boundary_band`` (m)
    by Gaussian steps of 0.02-0.3 rad, so configurations near and inside collision are common.

    Returns:
        ``q`` (B, n) rad, ``distance`` (B,) m (unclipped labels), ``uniform`` (B,) bool.
    """
    rng = np.random.default_rng(seed)
    cm = collision_model(robot)
    n_uniform = int(round(n_samples * uniform_fraction))
    q_uni = sample_configurations(cm, n_uniform, rng)
    log.info("labelling %d uniform configurations", n_uniform)
    d_uni = self_collision_labels(robot, q_uni, progress=True)
    seeds = q_uni[d_uni < boundary_band]
    if len(seeds) == 0:
        raise RuntimeError("no configuration near self-collision was sampled; raise n_samples")
    q_bnd = _perturb(cm, seeds, n_samples - n_uniform, rng)
    log.info("labelling %d near-boundary configurations (%d seeds)", len(q_bnd), len(seeds))
    d_bnd = self_collision_labels(robot, q_bnd, progress=True)
    return {
        "q": np.concatenate([q_uni, q_bnd]),
        "distance": np.concatenate([d_uni, d_bnd]),
        "uniform": np.arange(n_samples) < n_uniform,
    }


def fit_self_collision(
    q: np.ndarray,
    distance: np.ndarray,
    fit: FitConfig | None = None,
    config: SelfCollisionConfig | None = None,
    seed: int = 0,
) -> SelfCollisionNet:
    """Regress clipped signed distances (B,) m on configurations (B, n) rad with AdamW.

    The loss is a smooth-L1 on the error in units of ``out_scale``, weighted up by
    ``1 + boundary_weight * exp(-|d| / 1 cm)`` near contact, where the sign decides.
    """
    from tqdm import tqdm

    fit = fit or FitConfig()
    torch.manual_seed(seed)
    config = config or SelfCollisionConfig(n_joints=q.shape[1])
    net = SelfCollisionNet(config)
    qt = torch.as_tensor(q, dtype=torch.float32)
    yt = torch.as_tensor(np.clip(distance, *TARGET_CLIP), dtype=torch.float32)
    weight = 1.0 + fit.boundary_weight * torch.exp(-yt.abs() / 0.01)
    opt = torch.optim.AdamW(net.parameters(), lr=fit.lr, weight_decay=fit.weight_decay)
    steps = fit.epochs * math.ceil(len(qt) / fit.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=fit.lr, total_steps=steps)
    net.train()
    bar = tqdm(range(fit.epochs), desc="fit", unit="epoch", mininterval=1.0)
    for _ in bar:
        perm = torch.randperm(len(qt))
        total = 0.0
        for start in range(0, len(qt), fit.batch_size):
            idx = perm[start : start + fit.batch_size]
            err = (net(qt[idx]) - yt[idx]) / config.out_scale
            huber = torch.nn.functional.smooth_l1_loss(
                err, torch.zeros_like(err), reduction="none", beta=fit.huber_beta
            )
            loss = (weight[idx] * huber).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
        bar.set_postfix(loss=f"{total / len(qt):.4f}")
    return net.eval()


def evaluate_self_collision(
    net: SelfCollisionNet, q: np.ndarray, distance: np.ndarray
) -> dict[str, float]:
    """:func:`collision_metrics` of ``net`` on labelled configurations (B, n), (B,) m."""
    with torch.no_grad():
        pred = net(torch.as_tensor(q, dtype=torch.float32)).double().numpy()
    return collision_metrics(pred, np.clip(distance, *TARGET_CLIP))


def train_self_collision(
    robot: Robot,
    n_samples: int = 200_000,
    epochs: int = 60,
    seed: int = 0,
    out_path: str | Path | None = None,
    val_fraction: float = 0.1,
    fit: FitConfig | None = None,
    config: SelfCollisionConfig | None = None,
) -> dict:
    """Label configurations with MuJoCo, fit :class:`SelfCollisionNet`, save the checkpoint.

    Training data: ``n_samples`` from :func:`label_dataset` with ``seed``. Validation data: an
    independent draw of ``val_fraction * n_samples`` with ``seed + 1`` (a random split would
    leak: near-boundary samples are perturbations of shared seed configurations).

    Returns:
        Metrics of the collision decision (``distance < 0``) and the MAE: ``val`` (held-out
        mix), ``val_uniform`` / ``val_boundary`` (its uniform and near-boundary parts),
        ``train``, and timings; they are also stored in the checkpoint at ``out_path``.
    """
    t0 = time.perf_counter()
    train = label_dataset(robot, n_samples, seed)
    val = label_dataset(robot, max(int(round(n_samples * val_fraction)), 2), seed + 1)
    t_label = time.perf_counter() - t0
    n_labelled = len(train["q"]) + len(val["q"])
    fit = replace(fit or FitConfig(), epochs=epochs)
    t1 = time.perf_counter()
    net = fit_self_collision(train["q"], train["distance"], fit, config, seed)
    t_fit = time.perf_counter() - t1
    q, d, uni = val["q"], val["distance"], val["uniform"]
    metrics = {
        "val": evaluate_self_collision(net, q, d),
        "val_uniform": evaluate_self_collision(net, q[uni], d[uni]),
        "val_boundary": evaluate_self_collision(net, q[~uni], d[~uni]),
        "train": evaluate_self_collision(net, train["q"], train["distance"]),
        "label_seconds": round(t_label, 1),
        "fit_seconds": round(t_fit, 1),
        "label_ms_per_config": round(1e3 * t_label / n_labelled, 4),
    }
    cm = collision_model(robot)
    info = {
        "n_samples": int(len(train["q"])),
        "n_uniform": int(train["uniform"].sum()),
        "n_boundary": int((~train["uniform"]).sum()),
        "n_val": int(len(q)),
        "seed": seed,
        "val_seed": seed + 1,
        "fit": asdict(fit),
        "sampling_bounds": [cm.q_low.tolist(), cm.q_high.tolist()],
        "pairs": [list(p) for p in cm.pair_names],
        "mujoco": mujoco.__version__,
    }
    if out_path is not None:
        save_self_collision(net, out_path, robot.name, robot.joint_names, info, metrics)
    return metrics


# ------------------------------------------------------------------ checkpoints
def save_self_collision(
    net: SelfCollisionNet,
    path: str | Path,
    robot: str,
    joint_names: tuple[str, ...],
    data: dict,
    metrics: dict,
) -> None:
    """Write a self-contained checkpoint (weights, architecture, feature spec, provenance)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "version": CHECKPOINT_VERSION,
            "robot": robot,
            "config": asdict(net.config),
            "features": {"type": FEATURES, "joint_names": list(joint_names)},
            "target": {"units": "m", "clip": list(TARGET_CLIP), "distmax": DISTMAX},
            "data": data,
            "metrics": metrics,
            "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        },
        path,
    )
