"""Collection of offline Maze datasets: expert and random-play episodes at 40 Hz.

For every episode slot (``expert_00000`` ... / ``random_00000`` ...) a sequence of attempts is
tried, each with its own layout seed (:func:`episode_seed`):

1. reset the task with the attempt's seed; plan a contact-permitting joint-space path from
   the start to the goal with RRT-Connect (:mod:`tactic.data.rrt`); no path within the
   budget: next attempt (the start/goal pair is not known to be feasible). A driver whose
   entry says ``path=False`` (Granular's pushing drivers, :mod:`tactic.data.push`) gets no
   path and no plan is made;
2. drive the arm in closed loop on an image-free copy of the environment: the expert driver
   (default ``track``: the path tracked by a joint-velocity P-controller; or ``tactic-k``, a
   controller passed in by the caller) or random play (``cfg.random``; drivers are looked up
   in :data:`tactic.data.drivers.DRIVERS`); an expert attempt that does not reach the goal
   is rejected (only successful expert episodes are kept), unless its driver's entry says
   ``success_only=False`` (Granular's scripted pushes: progress toward the pile is the
   demonstration, whether or not the pile is complete when the episode ends);
3. replay the executed commands on the rendering environment, recording every observation
   (RGB-D, segmentation, proximity mask, taxel forces, proprioception), the goal, the flags
   and the progress variables; the replay is checked to reproduce the simulated joint
   trajectory (the physics does not depend on rendering), so rejected attempts never pay
   for rendering;
4. write the episode atomically (:mod:`tactic.data.storage`).

Collection is resumable (complete episodes on disk are skipped, a crash's temporary
directory is removed and that episode redone, a broken episode is moved to ``quarantine/``
and redone, anything else under ``episodes/`` is left alone) and runs in parallel worker
processes (:mod:`tactic.data.workers`). One collection writes a dataset at a time
(:class:`~tactic.data.storage.DatasetLock`). At the end the normalisation statistics, the
``k_spr`` fit and a summary are written to ``stats.json``.

The configuration and its presets live in :mod:`tactic.data.presets`.

Examples:
    >>> from tactic.data.collect import collect
    >>> from tactic.data.presets import preset
    >>> report = collect("data/maze_ci", preset("ci"), workers=1)  # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tactic.data.drivers import DRIVERS
from tactic.data.metadata import dataset_metadata
from tactic.data.presets import PRESETS, CollectConfig, config_from_dict, episode_seed, preset
from tactic.data.schema import IMAGE_KEYS, KINDS, PROGRESS, ROW_KEYS, TASK_ROW_KEYS
from tactic.data.stats import write_stats
from tactic.data.storage import (
    META_FILE,
    STATS_FILE,
    DatasetError,
    DatasetLock,
    episode_name,
    jsonable,
    quarantine,
    read_json,
    remove_temporary,
    scan_dataset,
    write_episode,
    write_index,
    write_json_atomic,
)
from tactic.data.workers import Interrupted, run_pool, stop_on_signals

if TYPE_CHECKING:
    from tensordict import TensorDict

    from tactic.ray_pool import RayConfig

# re-exported: callers of the collection find its configuration here too
__all__ = [
    "PRESETS",
    "CollectConfig",
    "Collector",
    "collect",
    "config_from_dict",
    "dataset_metadata",
    "episode_seed",
    "preset",
    "progress_variables",
    "rows_to_episode",
    "write_stats",
]

log = logging.getLogger(__name__)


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
        actions: T executed commands (n_dof,) rad/s.
        images: keep the image modalities.
    """
    import torch

    from tactic import keys

    if len(rows) != len(actions) + 1:
        raise ValueError(f"need one more row than actions, got {len(rows)} and {len(actions)}")
    # ACTION and PROGRESS are added below
    select = [k for k in ROW_KEYS if k not in (keys.ACTION, PROGRESS)]
    select += list(IMAGE_KEYS) if images else []
    present = rows[0].keys(True)
    select += [k for k in TASK_ROW_KEYS if k in present]  # a task's own entries (particles)
    td = torch.stack([r.select(*select) for r in rows])
    n = td.batch_size[0]
    n_dof = td.get(keys.Q).shape[-1]
    act = torch.zeros(n, n_dof, dtype=torch.float32)
    if actions:
        act[:-1] = torch.stack([torch.as_tensor(a, dtype=torch.float32) for a in actions])
    td.set(keys.ACTION, act)
    td.set(PROGRESS, torch.as_tensor(progress_variables(td)))
    if images:
        seg = td.get(keys.SEGMENTATION)
        td.set(keys.SEGMENTATION, seg.to(torch.uint8))  # ids 0..2: lossless, 8x smaller
    return td


def build_driver(name: str, cfg: CollectConfig, env, controller: Callable | None = None):
    """Build registered driver ``name`` for ``env`` with what its builder takes.

    ``cfg`` is the :class:`CollectConfig` field named by the entry's ``config`` metadata,
    ``dt`` the env's control period (s), and ``controller`` is built by the factory
    ``controller(env)`` (for drivers whose entry names a ``controller``).

    Raises:
        KeyError: unknown driver name (listing the known ones).
        ValueError: a driver that needs a controller, without a factory.
    """
    entry = DRIVERS.entry(name)
    accepted = entry.accepted() or []
    kw = {}
    if "cfg" in accepted and "config" in entry.meta:
        kw["cfg"] = getattr(cfg, entry.meta["config"])
    if "dt" in accepted:
        kw["dt"] = env.cfg.control_dt
    if "controller" in accepted:
        if controller is None:
            raise ValueError(
                f"driver {name!r} drives with the controller {entry.meta.get('controller')!r}, "
                "which the caller passes in: collect(..., controller=factory) with "
                "factory(env) -> controller (tactic collect builds it with "
                "tactic.planners.controller.make_controller)"
            )
        kw["controller"] = controller(env)
    return DRIVERS.make(name, **kw)


class Collector:
    """Per-process collection state: an image-free simulation env, a rendering env, drivers.

    Args:
        cfg: what to collect.
        controller: factory ``controller(env) -> Controller`` for an expert driver that
            drives with a controller (``cfg.expert == "tactic-k"``); unused otherwise.
    """

    def __init__(self, cfg: CollectConfig, controller: Callable | None = None) -> None:
        from tactic.envs import make

        for kind, name in (("expert", cfg.expert), ("random", cfg.random)):
            if DRIVERS.entry(name).meta.get("kind") != kind:
                known = [n for n, e in DRIVERS.items() if e.meta.get("kind") == kind]
                raise KeyError(f"unknown {kind} driver {name!r}; known: {sorted(known)}")
        self.cfg = cfg
        self.sim = make(cfg.task, seed=cfg.seed, images=False)
        self.rec = (
            make(cfg.task, seed=cfg.seed, images=True, image_size=cfg.image_size)
            if cfg.images
            else None
        )
        self.drivers = {
            "expert": build_driver(cfg.expert, cfg, self.sim, controller),
            "random": build_driver(cfg.random, cfg, self.sim),
        }
        self.driver_names = {"expert": cfg.expert, "random": cfg.random}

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
        return store_episode(root, *self.episode(kind, index))

    def episode(self, kind: str, index: int) -> tuple[dict, TensorDict | None, dict]:
        """Collect episode slot ``(kind, index)`` without writing it.

        Returns:
            ``(info, td, timing)``: the ``episode.json`` fields, the (rows,) episode and the
            seconds spent planning / simulating / recording; for a slot without an accepted
            attempt ``({"name", "kind", "index", "failed": True, "attempts"}, None, {})``.
            :func:`store_episode` writes it.
        """
        import torch

        from tactic import keys
        from tactic.data.rrt import plan

        cfg, env = self.cfg, self.sim
        name = episode_name(kind, index)
        steps = round(cfg.seconds(kind) / env.cfg.control_dt)
        driver = self.drivers[kind]
        meta = DRIVERS.entry(self.driver_names[kind]).meta
        needs_path, success_only = meta.get("path", True), meta.get("success_only", True)
        attempts = []
        t_plan = t_sim = 0.0
        for attempt in range(cfg.max_attempts):
            seed = episode_seed(cfg.seed, kind, index, attempt)
            rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
            env.cfg.max_steps = steps
            env.set_seed(seed)
            td0 = env.reset()
            res = None
            if needs_path:
                t0 = time.perf_counter()
                res = plan(env, cfg.planner, seed=seed)
                t_plan += time.perf_counter() - t0
            # a driver without a path needs no plan: its attempts count as planned
            row = {"attempt": attempt, "seed": seed, "planned": res is None or res.success}
            if not row["planned"]:
                attempts.append(row)
                continue
            driver.reset(env, None if res is None else res.path, rng)
            t0 = time.perf_counter()
            sim_rows, actions = self._rollout(env, td0, driver, steps)
            t_sim += time.perf_counter() - t0
            success = bool(sim_rows[-1].get(keys.SUCCESS).item())
            row.update(success=success, steps=len(actions))
            attempts.append(row)
            if kind == "expert" and success_only and not success:
                continue
            break
        else:
            return {
                "name": name,
                "kind": kind,
                "index": index,
                "failed": True,
                "attempts": attempts,
            }, None, {}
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
            "driver": self.driver_names[kind],
            "success": success,
            "steps": len(actions),
            "duration_s": len(actions) * env.cfg.control_dt,
            "max_force": float(forces.max()),
            "force_violation_rows": int(td.get(keys.FORCE_VIOLATION).sum()),
            "final_goal_distance": float(td.get(keys.GOAL_DIST)[-1]),
            "replay_max_dq": dq,
            "attempts": attempts,
            "plan": plan_info(res),
            "layout": {k: v for k, v in env.layout.items()},
            "driver_params": driver_params(driver),
        }
        return info, td, {"plan_s": t_plan, "sim_s": t_sim, "record_s": t_rec}


def plan_info(res) -> dict | None:
    """The ``plan`` entry of ``episode.json``: the RRT result, or None for a driver without a
    path (:data:`~tactic.data.drivers.DRIVERS` entry ``path=False``)."""
    if res is None:
        return None
    return {
        "iters": res.iters,
        "checks": res.checks,
        "seconds": res.seconds,
        "start_repaired": res.start_repaired,
        "goal_repaired": res.goal_repaired,
        "length_rad": res.length(),
        "path": res.path,
    }


def store_episode(root: Path, info: dict, td: TensorDict | None, timing: dict) -> dict:
    """Write an episode of :meth:`Collector.episode` under ``root``; returns its info with
    ``name``, ``rows`` and ``timing`` (a failed slot's info is returned as it is)."""
    if td is None:
        return info
    name = episode_name(info["kind"], info["index"])
    t0 = time.perf_counter()
    write_episode(root, name, td, info)
    return {**info, "timing": {**timing, "write_s": time.perf_counter() - t0},
            "rows": int(td.batch_size[0]), "name": name}  # fmt: skip


def driver_params(driver) -> dict:
    """The per-episode random parameters of a driver (drift, sigma, speed) for episode.json."""
    return {
        k: float(v)
        for k, v in vars(driver).items()
        if k in ("drift", "sigma", "speed") and isinstance(v, (int, float))
    }


# --------------------------------------------------------------------------- orchestration
def _tidy(root: Path, cfg: CollectConfig) -> tuple[dict[str, dict], list[str], list[str]]:
    """Under the lock: drop temporaries, quarantine broken episodes, return the complete ones.

    Returns:
        (name -> episode.json of the dataset's episodes, removed temporaries, quarantined).
    """
    removed = remove_temporary(root)
    if removed:
        log.warning("removed incomplete episodes left by an interrupted run: %s", removed)
    scan = scan_dataset(root)
    broken = dict(scan.broken)
    for name, info in scan.episodes.items():
        # an episode of another dataset (same slot name) is not this slot's episode
        want = episode_seed(cfg.seed, info["kind"], info["index"], info.get("attempt", -1))
        if info.get("seed") != want:
            broken[name] = (
                f"episode {name}: seed {info.get('seed')} is not this dataset's seed for "
                f"attempt {info.get('attempt')} ({want})"
            )
    for name, reason in broken.items():
        quarantine(root, name, reason)
        scan.episodes.pop(name, None)
    if broken and (root / STATS_FILE).exists():
        # it counted the quarantined episodes; rewritten when this collection ends
        (root / STATS_FILE).unlink()
    if scan.foreign:
        log.warning(
            "%s holds entries that are not episodes of this dataset; they are left alone "
            "and not used: %s", root / "episodes", scan.foreign
        )  # fmt: skip
    return scan.episodes, removed, sorted(broken)


def collect(
    out: str | Path,
    cfg: CollectConfig,
    workers: int = 1,
    progress: bool = True,
    kinds: tuple[str, ...] = KINDS,
    controller: Callable | None = None,
    ray: RayConfig | None = None,
) -> dict:
    """Collect (or resume) a dataset into ``out``; returns a report.

    Args:
        out: dataset directory (created if needed).
        cfg: what to collect; must match the dataset's metadata when resuming (episode counts
            may grow).
        workers: processes (1 = in this process).
        progress: show a progress bar.
        kinds: the kinds to collect now (both by default).
        controller: factory ``controller(env) -> Controller`` for an expert driver that
            drives with a controller (``tactic-k``); picklable when ``workers > 1`` or with
            ``ray`` (e.g. a ``functools.partial`` of a module-level function).
        ray: run every episode as one Ray task (:mod:`tactic.ray_pool`) instead of
            ``workers`` processes; this process writes each episode as it arrives.

    Returns:
        ``collected`` (new episodes), ``skipped`` (already on disk), ``failed`` (slots without
        an accepted attempt), ``removed`` (temporary directories deleted), ``quarantined``
        (broken episodes moved to ``quarantine/`` and collected again), ``seconds``,
        ``frames`` (new rows), ``acceptance`` per kind (accepted / attempts with a plan) and
        ``plan_rate`` (attempts with a plan / attempts), and ``stats`` (``stats.json``).

    Raises:
        DatasetError: another collection holds the dataset, or its configuration differs.
        Interrupted: SIGINT or SIGTERM; the workers are stopped and what finished is kept.
    """
    from tqdm import tqdm

    os.environ.setdefault("MUJOCO_GL", "egl")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    with DatasetLock(root), stop_on_signals():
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
        done, removed, quarantined = _tidy(root, cfg)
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

        try:
            if ray is not None and jobs:
                from tactic.data.workers import ray_episode
                from tactic.ray_pool import run_ray

                items = [(cfg, controller, kind, i) for _, kind, i in jobs]
                run_ray(ray_episode, items, lambda _, res: handle(store_episode(root, *res)),
                        ray)  # fmt: skip
            elif workers <= 1 and jobs:
                import torch

                threads = torch.get_num_threads()
                torch.set_num_threads(1)
                worker = Collector(cfg, controller=controller)
                try:
                    for _, kind, i in jobs:
                        handle(worker.run(root, kind, i))
                finally:
                    worker.close()
                    torch.set_num_threads(threads)
            elif jobs:
                with contextlib.closing(run_pool(cfg, jobs, workers, controller, root)) as res:
                    for info in res:
                        handle(info)
        except Interrupted as e:
            bar.close()
            log.warning(
                "collection of %s interrupted by %s: %d episodes collected in this run, %d "
                "of %d slots left (queued ones cancelled); the index holds every finished "
                "episode, rerun the same command to resume",
                root, e, len(new), len(jobs) - len(new) - len(failed), len(jobs),
            )  # fmt: skip
            raise
        bar.close()
        stats = write_stats(root)
    report = {
        "collected": len(new),
        "skipped": skipped,
        "failed": [f["name"] for f in failed],
        "removed": removed,
        "quarantined": quarantined,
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

    return json.loads(json.dumps(jsonable(x)))
