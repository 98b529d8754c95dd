"""Collection of offline Maze datasets: expert and random-play episodes at 40 Hz.

For every episode slot (``expert_00000`` ... / ``random_00000`` ...) a sequence of attempts is
tried, each with its own layout seed (:func:`episode_seed`):

1. reset the task with the attempt's seed; plan a contact-permitting joint-space path from
   the start to the goal with RRT-Connect (:mod:`tactic.data.planner`); no path within the
   budget: next attempt (the start/goal pair is not known to be feasible);
2. drive the arm in closed loop on an image-free copy of the environment: the expert driver
   (default ``track``: the path tracked by a joint-velocity P-controller; or ``tactic-k``) or
   random play (:mod:`tactic.data.drivers`); an expert attempt that does not reach the goal
   is rejected (only successful expert episodes are kept);
3. replay the executed commands on the rendering environment, recording every observation
   (RGB-D, segmentation, proximity mask, taxel forces, proprioception), the goal, the flags
   and the progress variables; the replay is checked to reproduce the simulated joint
   trajectory (the physics does not depend on rendering), so rejected attempts never pay
   for rendering;
4. write the episode atomically (:mod:`tactic.data.storage`).

Collection is resumable (complete episodes on disk are skipped, a crash's temporary
directory is removed and that episode redone) and runs in parallel worker processes
(multiprocessing, spawn). At the end the normalisation statistics, the ``k_spr`` fit and a
summary are written to ``stats.json``.

Examples:
    >>> from tactic.data.collect import collect, preset
    >>> report = collect("data/maze_ci", preset("ci"), workers=1)  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import logging
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from tactic.data.drivers import RandomPlayConfig, TrackConfig
from tactic.data.planner import RRTConfig
from tactic.data.schema import IMAGE_KEYS, KINDS, PROGRESS, ROW_KEYS
from tactic.data.storage import (
    META_FILE,
    STATS_FILE,
    DatasetError,
    EpisodeStore,
    episode_name,
    read_json,
    remove_incomplete,
    row_spec,
    scan_episodes,
    write_episode,
    write_index,
    write_json_atomic,
)

log = logging.getLogger(__name__)

TAXEL_LAYOUT_FILE = "tactic/robots/data/kinova3_taxels.json"  # relative to the repository


@dataclass
class CollectConfig:
    """What to collect. The defaults are the paper's Maze dataset (App. "Offline dataset")."""

    task: str = "maze"
    n_expert: int = 125  # expert episodes (successful only)
    n_random: int = 125  # random-play episodes
    expert_seconds: float = 30.0  # s, time limit of an expert episode (ends at success)
    random_seconds: float = 30.0  # s, length of a random-play episode (ends early at success)
    image_size: int = 64  # px, square RGB-D / segmentation / proximity images
    images: bool = True  # record the image modalities
    expert: str = "track"  # expert driver: "track" (planner path) or "tactic-k"
    seed: int = 0  # base seed of every episode's layout and driver streams
    max_attempts: int = 20  # attempts per episode slot before giving up on it
    replay_tol: float = 1e-6  # rad, largest joint difference tolerated between sim and replay
    planner: RRTConfig = field(default_factory=RRTConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    random_play: RandomPlayConfig = field(default_factory=RandomPlayConfig)

    def count(self, kind: str) -> int:
        return {"expert": self.n_expert, "random": self.n_random}[kind]

    def seconds(self, kind: str) -> float:
        return {"expert": self.expert_seconds, "random": self.random_seconds}[kind]

    def fingerprint(self) -> dict:
        """Everything that must not change when a dataset is extended or resumed."""
        d = asdict(self)
        for k in ("n_expert", "n_random"):
            d.pop(k)
        return d


PRESETS: dict[str, dict] = {
    # a few short episodes, for tests and CI (about a minute on one core)
    "ci": dict(n_expert=2, n_random=2, expert_seconds=10.0, random_seconds=2.0, image_size=32),
    # collectable on a laptop CPU in well under an hour (about 15k frames at 64 x 64)
    "small": dict(n_expert=20, n_random=20, expert_seconds=15.0, random_seconds=15.0),
    # the paper's volume: 125 + 125 episodes of about 30 s
    "paper": dict(n_expert=125, n_random=125, expert_seconds=30.0, random_seconds=30.0),
}


def preset(name: str, **overrides) -> CollectConfig:
    """A :class:`CollectConfig` preset (``ci``, ``small``, ``paper``) with field overrides.

    Raises:
        KeyError: for an unknown preset name, listing the known ones.
    """
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; known presets: {sorted(PRESETS)}")
    cfg = CollectConfig(**PRESETS[name])
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise TypeError(f"unknown collection option {k!r}")
        setattr(cfg, k, v)
    return cfg


def config_from_dict(d: dict) -> CollectConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`CollectConfig` (e.g. from metadata)."""
    d = dict(d)
    sub = {"planner": RRTConfig, "track": TrackConfig, "random_play": RandomPlayConfig}
    for k, cls in sub.items():
        if k in d:
            vals = {f.name: d[k][f.name] for f in dataclasses.fields(cls) if f.name in d[k]}
            vals = {n: tuple(v) if isinstance(v, list) else v for n, v in vals.items()}
            d[k] = cls(**vals)
    return CollectConfig(**d)


def episode_seed(seed: int, kind: str, index: int, attempt: int) -> int:
    """The layout seed (uint32) of one attempt of one episode slot.

    Derived by hashing, so datasets never reuse the small consecutive seeds of
    ``tactic eval`` (0, 1, 2, ...) and slots stay independent of the collection order.
    """
    ss = np.random.SeedSequence([seed, KINDS.index(kind), index, attempt])
    return int(ss.generate_state(1)[0])


# --------------------------------------------------------------------------- episodes
def progress_variables(td) -> np.ndarray:
    """Progress variables ``xi`` (rows, 5) of an episode (see :data:`schema.PROGRESS`)."""
    from tactic import keys

    p = np.asarray(td.get(keys.EE_POS), dtype=np.float64)
    g = np.asarray(td.get(keys.GOAL_POS), dtype=np.float64)
    qa = np.asarray(td.get(keys.EE_QUAT), dtype=np.float64)
    qb = np.asarray(td.get(keys.GOAL_QUAT), dtype=np.float64)
    dot = np.abs((qa * qb).sum(-1)) / (np.linalg.norm(qa, axis=-1) * np.linalg.norm(qb, axis=-1))
    ang = 2 * np.arccos(np.clip(dot, 0.0, 1.0))
    d = g - p
    return np.column_stack([np.linalg.norm(d, axis=-1), d, ang]).astype(np.float32)


def rows_to_episode(rows: list, actions: list, images: bool):
    """Stack per-step observation TensorDicts into one stored (rows,) episode TensorDict.

    Args:
        rows: T + 1 observation TensorDicts (from ``reset`` and ``step(...)["next"]``).
        actions: T executed commands (7,) rad/s.
        images: keep the image modalities.
    """
    import torch

    from tactic import keys

    if len(rows) != len(actions) + 1:
        raise ValueError(f"need one more row than actions, got {len(rows)} and {len(actions)}")
    # ACTION and PROGRESS are added below
    select = [k for k in ROW_KEYS if k not in (keys.ACTION, PROGRESS)]
    select += list(IMAGE_KEYS) if images else []
    td = torch.stack([r.select(*select) for r in rows])
    n = td.batch_size[0]
    act = torch.zeros(n, 7, dtype=torch.float32)
    if actions:
        act[:-1] = torch.stack([torch.as_tensor(a, dtype=torch.float32) for a in actions])
    td.set(keys.ACTION, act)
    td.set(PROGRESS, torch.as_tensor(progress_variables(td)))
    if images:
        seg = td.get(keys.SEGMENTATION)
        td.set(keys.SEGMENTATION, seg.to(torch.uint8))  # ids 0..2: lossless, 8x smaller
    return td


class Collector:
    """Per-process collection state: an image-free simulation env, a rendering env, drivers."""

    def __init__(self, cfg: CollectConfig) -> None:
        from tactic.data.drivers import PathTracker, RandomPlay, TacticKExpert
        from tactic.envs import make

        self.cfg = cfg
        self.sim = make(cfg.task, seed=cfg.seed, images=False)
        self.rec = (
            make(cfg.task, seed=cfg.seed, images=True, image_size=cfg.image_size)
            if cfg.images
            else None
        )
        dt = self.sim.cfg.control_dt
        if cfg.expert == "track":
            expert = PathTracker(cfg.track, dt=dt)
        elif cfg.expert == "tactic-k":
            expert = TacticKExpert("tactic-k")
        else:
            raise KeyError(f"unknown expert driver {cfg.expert!r}; known: ['tactic-k', 'track']")
        self.drivers = {"expert": expert, "random": RandomPlay(cfg.random_play, dt=dt)}

    def close(self) -> None:
        self.sim.close()
        if self.rec is not None:
            self.rec.close()

    def _rollout(self, env, td, driver, steps: int):
        """Closed loop on ``env`` from its reset TensorDict ``td``: (rows, actions) until
        done or ``steps`` commands."""
        from tactic import keys

        rows, actions = [td], []
        for _ in range(steps):
            u = driver(td)
            td.set(keys.ACTION, u)
            actions.append(u.detach().clone())
            td = env.step(td)["next"]
            rows.append(td)
            if td.get(keys.DONE).item():
                break
        return rows, actions

    def _replay(self, seed: int, actions: list, steps: int) -> list:
        from tactic import keys

        env = self.rec
        env.cfg.max_steps = steps
        env.set_seed(seed)
        td = env.reset()
        rows = [td]
        for u in actions:
            td.set(keys.ACTION, u)
            td = env.step(td)["next"]
            rows.append(td)
        return rows

    def run(self, root: Path, kind: str, index: int) -> dict:
        """Collect and store episode slot ``(kind, index)``; returns its info (or a failure)."""
        import torch

        from tactic import keys
        from tactic.data.planner import plan

        cfg, env = self.cfg, self.sim
        name = episode_name(kind, index)
        steps = round(cfg.seconds(kind) / env.cfg.control_dt)
        driver = self.drivers[kind]
        attempts = []
        t_plan = t_sim = 0.0
        for attempt in range(cfg.max_attempts):
            seed = episode_seed(cfg.seed, kind, index, attempt)
            rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
            env.cfg.max_steps = steps
            env.set_seed(seed)
            td0 = env.reset()
            t0 = time.perf_counter()
            res = plan(env, cfg.planner, seed=seed)
            t_plan += time.perf_counter() - t0
            row = {"attempt": attempt, "seed": seed, "planned": res.success}
            if not res.success:
                attempts.append(row)
                continue
            driver.reset(env, res.path, rng)
            t0 = time.perf_counter()
            sim_rows, actions = self._rollout(env, td0, driver, steps)
            t_sim += time.perf_counter() - t0
            success = bool(sim_rows[-1].get(keys.SUCCESS).item())
            row.update(success=success, steps=len(actions))
            attempts.append(row)
            if kind == "expert" and not success:
                continue
            break
        else:
            return {
                "name": name,
                "kind": kind,
                "index": index,
                "failed": True,
                "attempts": attempts,
            }
        t0 = time.perf_counter()
        if self.rec is not None:
            rows = self._replay(seed, actions, steps)
            q_sim = torch.stack([r.get(keys.Q) for r in sim_rows])
            q_rec = torch.stack([r.get(keys.Q) for r in rows])
            dq = float((q_sim - q_rec).abs().max())
            if dq > cfg.replay_tol:
                raise RuntimeError(
                    f"episode {name}: replay with rendering diverged from the simulation by "
                    f"{dq:.3g} rad; the environment is not deterministic"
                )
        else:
            rows, dq = sim_rows, 0.0
        t_rec = time.perf_counter() - t0
        td = rows_to_episode(rows, actions, cfg.images)
        forces = td.get(keys.TACTILE)
        info = {
            "kind": kind,
            "index": index,
            "seed": seed,
            "attempt": attempt,
            "driver": cfg.expert if kind == "expert" else "random",
            "success": success,
            "steps": len(actions),
            "duration_s": len(actions) * env.cfg.control_dt,
            "max_force": float(forces.max()),
            "force_violation_rows": int(td.get(keys.FORCE_VIOLATION).sum()),
            "final_goal_distance": float(td.get(keys.GOAL_DIST)[-1]),
            "replay_max_dq": dq,
            "attempts": attempts,
            "plan": {
                "iters": res.iters,
                "checks": res.checks,
                "seconds": res.seconds,
                "start_repaired": res.start_repaired,
                "goal_repaired": res.goal_repaired,
                "length_rad": res.length(),
                "path": res.path,
            },
            "layout": {k: v for k, v in env.layout.items()},
            "driver_params": _driver_params(driver),
        }
        t0 = time.perf_counter()
        write_episode(root, name, td, info)
        info["timing"] = {
            "plan_s": t_plan,
            "sim_s": t_sim,
            "record_s": t_rec,
            "write_s": time.perf_counter() - t0,
        }
        info["rows"] = int(td.batch_size[0])
        info["name"] = name
        return info


def _driver_params(driver) -> dict:
    return {
        k: float(v)
        for k, v in vars(driver).items()
        if k in ("drift", "sigma", "speed") and isinstance(v, (int, float))
    }


# --------------------------------------------------------------------------- metadata
def _versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("tactic", "torch", "torchrl", "tensordict", "mujoco", "numpy", "lightning"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def dataset_metadata(cfg: CollectConfig) -> dict:
    """The ``metadata.json`` of a dataset collected with ``cfg`` (builds one env to read it)."""
    import hashlib
    import json

    from tactic.envs import make
    from tactic.robots.assets import DATA_DIR

    env = make(cfg.task, seed=cfg.seed, images=cfg.images, image_size=cfg.image_size)
    td = env.reset()
    episode = rows_to_episode([td], [], cfg.images)
    layout_path = DATA_DIR / "kinova3_taxels.json"
    layout_bytes = layout_path.read_bytes()
    camera = None
    if env.camera is not None:
        camera = {
            "K": env.camera.K,
            "T_base_cam": env.camera.extrinsic(env.data),
            "height": env.camera.height,
            "width": env.camera.width,
            "fovy_deg": float(env.model.cam_fovy[env.ix.camera]),
            "depth": "metres along the optical axis, 0 where nothing was hit",
        }
    meta = {
        "format_version": 1,
        "task": cfg.task,
        "robot": {
            "name": env.robot.name,
            "n_dof": env.robot.n_dof,
            "n_taxels": env.robot.n_taxels,
            "joint_names": list(env.robot.joint_names),
            "q_min": env.robot.q_min,
            "q_max": env.robot.q_max,
            "qd_max": env.robot.qd_max,
        },
        "taxel_layout": {
            "file": TAXEL_LAYOUT_FILE,
            "sha256": hashlib.sha256(layout_bytes).hexdigest(),
            "content": json.loads(layout_bytes),
        },
        "camera": camera,
        "control": {
            "dt_s": env.cfg.control_dt,
            "rate_hz": 1.0 / env.cfg.control_dt,
            "physics_dt_s": float(env.model.opt.timestep),
            "f_safe_N": env.cfg.f_safe,
            "action": "commanded joint velocity, rad/s, applied after the row's observation",
        },
        "image_size": [cfg.image_size, cfg.image_size] if cfg.images else None,
        "images": cfg.images,
        "row_keys": row_spec(episode),
        "env_config": asdict(env.cfg),
        "collection": asdict(cfg),
        "fingerprint": cfg.fingerprint(),
        "seed": cfg.seed,
        "versions": _versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    env.close()
    return meta


# --------------------------------------------------------------------------- orchestration
_WORKER: Collector | None = None


def _init_worker(cfg: CollectConfig) -> None:
    global _WORKER
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)
    _WORKER = Collector(cfg)


def _run_job(job: tuple[str, str, int]) -> dict:
    root, kind, index = job
    return _WORKER.run(Path(root), kind, index)


class _Lock:
    """One collection per dataset directory at a time (a pid file; stale ones are taken)."""

    def __init__(self, root: Path) -> None:
        self.path = root / ".collect.lock"

    def __enter__(self):
        if self.path.exists():
            try:
                pid = int(self.path.read_text().strip() or 0)
                os.kill(pid, 0)
                alive = pid != os.getpid()
            except (ValueError, ProcessLookupError):
                alive = False
            except PermissionError:
                alive = True
            if alive:
                raise DatasetError(f"{self.path.parent} is being collected by process {pid}")
        self.path.write_text(str(os.getpid()))
        return self

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


def collect(
    out: str | Path,
    cfg: CollectConfig,
    workers: int = 1,
    progress: bool = True,
    kinds: tuple[str, ...] = KINDS,
) -> dict:
    """Collect (or resume) a dataset into ``out``; returns a report.

    Args:
        out: dataset directory (created if needed).
        cfg: what to collect; must match the dataset's metadata when resuming (episode counts
            may grow).
        workers: processes (1 = in this process).
        progress: show a progress bar.
        kinds: the kinds to collect now (both by default).

    Returns:
        ``collected`` (new episodes), ``skipped`` (already on disk), ``failed`` (slots without
        an accepted attempt), ``removed`` (incomplete episodes deleted), ``seconds``,
        ``frames`` (new rows), ``acceptance`` per kind (accepted / attempts with a plan) and
        ``plan_rate`` (attempts with a plan / attempts), and ``stats`` (``stats.json``).
    """
    from tqdm import tqdm

    os.environ.setdefault("MUJOCO_GL", "egl")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    with _Lock(root):
        meta_path = root / META_FILE
        if meta_path.exists():
            meta = read_json(meta_path, f"dataset {root}")
            if meta.get("fingerprint") != _roundtrip(cfg.fingerprint()):
                raise DatasetError(
                    f"dataset {root} was collected with another configuration "
                    f"(see {meta_path}); use a new --out or the same options"
                )
            meta["collection"] = asdict(cfg)
            write_json_atomic(meta_path, meta)
        else:
            write_json_atomic(meta_path, dataset_metadata(cfg))
        removed = remove_incomplete(root)
        if removed:
            log.warning("removed incomplete episodes left by an interrupted run: %s", removed)
        done = scan_episodes(root)
        write_index(root, done)
        jobs = [
            (str(root), kind, i)
            for kind in kinds
            for i in range(cfg.count(kind))
            if episode_name(kind, i) not in done
        ]
        # interleave kinds so partial datasets hold both
        jobs.sort(key=lambda j: (j[2], j[1]))
        skipped = sum(cfg.count(k) for k in kinds) - len(jobs)
        new, failed, frames = [], [], 0
        bar = tqdm(total=len(jobs), desc=f"collect {root.name}", unit="ep", disable=not progress)

        def handle(info: dict) -> None:
            nonlocal frames
            if info.get("failed"):
                failed.append(info)
                log.warning(
                    "%s: no accepted attempt in %d tries", info["name"], len(info["attempts"])
                )
            else:
                done[info["name"]] = info
                new.append(info)
                frames += info["rows"]
                write_index(root, done)
            bar.update(1)
            bar.set_postfix(frames=frames, failed=len(failed))

        if workers <= 1 and jobs:
            import torch

            threads = torch.get_num_threads()
            _init_worker(cfg)
            try:
                for job in jobs:
                    handle(_run_job(job))
            finally:
                _WORKER.close()
                torch.set_num_threads(threads)
        elif jobs:
            import multiprocessing as mp

            ctx = mp.get_context("spawn")
            with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(cfg,)) as p:
                for info in p.imap_unordered(_run_job, jobs):
                    handle(info)
        bar.close()
        stats = write_stats(root)
    report = {
        "collected": len(new),
        "skipped": skipped,
        "failed": [f["name"] for f in failed],
        "removed": removed,
        "seconds": time.perf_counter() - t_start,
        "frames": frames,
        "acceptance": {},
        "plan_rate": {},
        "stats": stats,
    }
    for kind in kinds:
        att = [a for e in new + failed if e["kind"] == kind for a in e["attempts"]]
        planned = [a for a in att if a["planned"]]
        accepted = sum(1 for e in new if e["kind"] == kind)
        report["acceptance"][kind] = accepted / len(planned) if planned else float("nan")
        report["plan_rate"][kind] = len(planned) / len(att) if att else float("nan")
    return report


def _roundtrip(x):
    import json

    from tactic.data.storage import _jsonable

    return json.loads(json.dumps(_jsonable(x)))


def write_stats(root: str | Path) -> dict:
    """Compute and store ``stats.json`` of the dataset at ``root`` (all indexed episodes)."""
    from tactic.data.stats import fit_k_spr, normalization_stats, summary

    root = Path(root)
    store = EpisodeStore(root)
    if not len(store):
        return {}
    meta = store.meta
    stats = {
        "normalization": normalization_stats(store._tds),
        "k_spr": fit_k_spr(store._tds),
        "summary": summary(
            store._tds, store.entries, meta["control"]["dt_s"], meta["control"]["f_safe_N"]
        ),
        "episodes": len(store),
        "rows": int(store.rows.sum()),
    }
    write_json_atomic(root / STATS_FILE, stats)
    return stats
