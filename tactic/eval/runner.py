"""Closed-loop episodes: a named controller against a ``tactic.envs`` task."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from tactic import keys
from tactic.eval.metrics import force_violations, mean_action_magnitude, mean_jerk

log = logging.getLogger(__name__)


@dataclass
class EpisodeTrace:
    """Per-step record of one episode (time along axis 0)."""

    seed: int
    forces: list = field(default_factory=list)  # (22,) N
    actions: list = field(default_factory=list)  # (7,) rad/s
    goal_dist: list = field(default_factory=list)  # m
    unsensed: list = field(default_factory=list)  # N
    plan_ms: list = field(default_factory=list)
    frames: list = field(default_factory=list)  # RGB frames, when recorded
    success: bool = False
    steps: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "forces": np.asarray(self.forces, dtype=np.float32).reshape(-1, 22),
            "actions": np.asarray(self.actions, dtype=np.float32).reshape(-1, 7),
            "goal_dist": np.asarray(self.goal_dist, dtype=np.float32),
            "unsensed": np.asarray(self.unsensed, dtype=np.float32),
        }


def run_episode(env, controller, seed: int, record_frames: bool = False) -> EpisodeTrace:
    """Run one seeded episode to success or timeout."""
    env.set_seed(seed)
    td = env.reset()
    goal = env.goal_observation() if controller.needs_goal_observation else None
    controller.reset(goal_observation=goal)
    tr = EpisodeTrace(seed=seed)
    while True:
        t = time.perf_counter()
        controller(td)
        tr.plan_ms.append((time.perf_counter() - t) * 1e3)
        tr.actions.append(td.get(keys.ACTION).cpu().numpy().copy())
        out = env.step(td)["next"]
        tr.forces.append(out.get(keys.TACTILE).cpu().numpy())
        tr.goal_dist.append(float(out.get(keys.GOAL_DIST)))
        tr.unsensed.append(float(out.get(keys.UNSENSED_FORCE)))
        if record_frames and keys.RGB in out.keys(True):
            tr.frames.append(out.get(keys.RGB).cpu().numpy())
        tr.steps += 1
        if out.get(keys.DONE).item():
            tr.success = bool(out.get(keys.SUCCESS).item())
            return tr
        td = out


def episode_record(tr: EpisodeTrace, dt: float, f_safe: float) -> dict:
    """The per-episode row of ``episodes.csv``."""
    a = tr.arrays()
    return {
        "seed": tr.seed,
        "success": tr.success,
        "steps": tr.steps,
        "ttc_s": tr.steps * dt if tr.success else float("nan"),
        "fv": force_violations(a["forces"], f_safe),
        "jerk": mean_jerk(a["actions"], dt),
        "action_mag": mean_action_magnitude(a["actions"]),
        "max_force": float(a["forces"].max()) if len(a["forces"]) else 0.0,
        "max_unsensed": float(a["unsensed"].max()) if len(a["unsensed"]) else 0.0,
        "final_goal_dist": float(a["goal_dist"][-1]) if len(a["goal_dist"]) else float("nan"),
        "plan_ms_median": float(np.median(tr.plan_ms)) if tr.plan_ms else float("nan"),
    }


def save_trace(tr: EpisodeTrace, path: Path) -> None:
    np.savez_compressed(path, **tr.arrays(), success=tr.success, seed=tr.seed)


def torch_threads(n: int | None) -> None:
    if n:
        torch.set_num_threads(n)


@dataclass(frozen=True)
class EpisodeJob:
    """One seeded episode of one controller on one task, and where its files go.

    Results land in ``out/episodes/<label>/<seed>.json`` (+ ``.npz`` trace); a job whose
    JSON exists is finished (resumable runs skip it). ``plot``/``video`` also write the
    force plot / mp4 of this episode next to ``out``.
    """

    task: str
    controller: str
    seed: int
    out: str
    label: str
    env_kwargs: tuple[tuple[str, object], ...] = ()
    checkpoints: tuple[tuple[str, object], ...] = ()
    plot: bool = False
    video: bool = False

    @property
    def path(self) -> Path:
        return Path(self.out) / "episodes" / self.label / f"{self.seed}.json"

    def done(self) -> dict | None:
        return json.loads(self.path.read_text()) if self.path.exists() else None


# per process: the controller and env of the last job's (task, controller), reused by the
# next job of the same pair (jobs are queued grouped, so a worker rarely rebuilds)
_LOADED: dict[tuple, tuple] = {}


def _loaded(job: EpisodeJob):
    from tactic.envs import make
    from tactic.planners.controller import CONTROLLERS, make_controller

    key = (job.task, job.controller, job.env_kwargs, job.checkpoints)
    if key not in _LOADED:
        for _, env in _LOADED.values():
            env.close()
        _LOADED.clear()
        spec = CONTROLLERS[job.controller]
        ctrl = make_controller(job.controller, **dict(job.checkpoints))
        env = make(job.task, seed=job.seed, images=spec.uses_images, **dict(job.env_kwargs))
        _LOADED[key] = (ctrl, env)
    return _LOADED[key]


def run_job(job: EpisodeJob) -> dict:
    """Run one episode job, write its JSON / trace (and plot / video), return its row."""
    from tactic.eval.report import plot_episode, write_json, write_video

    ctrl, env = _loaded(job)
    job.path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tr = run_episode(env, ctrl, job.seed, record_frames=job.video)
    wall = time.perf_counter() - t0
    row = {
        "controller": job.label,
        "task": job.task,
        **episode_record(tr, env.cfg.control_dt, env.cfg.f_safe),
        "wall_s": wall,
    }
    out = Path(job.out)
    stem = f"{job.label}_seed{job.seed}"
    if job.video and tr.frames:
        write_video(tr.frames, tr.arrays()["forces"], env.cfg.f_safe, out / f"{stem}.mp4")
    if job.plot:
        title = f"{job.label}, {job.task} seed {job.seed}"
        plot_episode(
            tr.arrays(), env.cfg.control_dt, env.cfg.f_safe, out / f"{stem}_forces.png", title=title
        )
    save_trace(tr, job.path.with_suffix(".npz"))
    write_json(job.path, row)  # last: its existence marks the job finished
    return row


def _init_worker(threads: int) -> None:
    torch.set_num_threads(threads)
    logging.basicConfig(level=logging.WARNING)


def run_jobs(
    jobs: Iterable[EpisodeJob],
    workers: int = 1,
    threads: int = 1,
    on_done: Callable[[EpisodeJob, dict], None] | None = None,
) -> list[dict]:
    """Run episode jobs in this process (``workers <= 1``) or in worker processes.

    Workers are ``spawn``ed (MuJoCo's GL contexts and torch threads do not survive a fork),
    each with ``threads`` torch threads; results are identical to a serial run because every
    episode resets the controller and seeds the env. ``on_done(job, row)`` is called in
    this process as each job finishes (progress bars). Returns the rows in job order.
    """
    jobs = list(jobs)
    rows: dict[int, dict] = {}
    if workers <= 1:
        for i, job in enumerate(jobs):
            rows[i] = run_job(job)
            if on_done:
                on_done(job, rows[i])
        return [rows[i] for i in range(len(jobs))]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_init_worker, initargs=(threads,)
    ) as ex:
        futures = {ex.submit(run_job, job): i for i, job in enumerate(jobs)}
        for f in as_completed(futures):
            i = futures[f]
            rows[i] = f.result()
            if on_done:
                on_done(jobs[i], rows[i])
    return [rows[i] for i in range(len(jobs))]
