"""Closed-loop episodes: a named controller against a ``tactic.envs`` task.

Sizes (taxels, joints), the control period and F_safe of the metrics come from the task's
:class:`~tactic.envs.task.TaskSpec` (``env.task``), and controllers are built for it
(``make_controller(name, task=env.task, ...)``).
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from tensordict import TensorDictBase

from tactic import keys
from tactic.eval.metrics import (
    force_violations,
    link_force_violations,
    mean_action_magnitude,
    mean_jerk,
    person_force_metrics,
)

if TYPE_CHECKING:
    from tactic.ray_pool import RayConfig

log = logging.getLogger(__name__)

# per-step entries of tasks with a person (Bed Bathing), recorded when a task reports them:
# trace array name -> key
TASK_INFO = {
    "coverage": keys.WIPE_COVERAGE,  # fraction of the wipe points wiped so far
    "tool_force": keys.TOOL_FORCE,  # N, the tool on the wiped limb
    "person_force": keys.PERSON_FORCE,  # N, the largest push of one robot body on the person
}


@dataclass
class EpisodeTrace:
    """Per-step record of one episode (time along axis 0).

    ``n_taxels`` and ``n_dof`` (from the task) shape the arrays of an episode that ended
    before its first step.
    """

    seed: int
    n_taxels: int
    n_dof: int
    forces: list = field(default_factory=list)  # (n_taxels,) N per step
    actions: list = field(default_factory=list)  # (n_dof,) rad/s per step
    goal_dist: list = field(default_factory=list)  # m
    unsensed: list = field(default_factory=list)  # N
    plan_ms: list = field(default_factory=list)
    # (n_links, 2) N per step: arm-vs-world normal contact force per arm body from the
    # simulator, split into (sensed by a pad, unsensed); empty for envs without a skin model
    link_force: list = field(default_factory=list)
    link_names: tuple = ()
    frames: list = field(default_factory=list)  # RGB frames, when recorded
    # TASK_INFO name -> per-step floats, for a task that reports those entries
    task_info: dict = field(default_factory=dict)
    success: bool = False
    steps: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        """``forces`` (T, n_taxels) N, ``actions`` (T, n_dof) rad/s, ``goal_dist`` (T,) m,
        ``unsensed`` (T,) N; and the task's :data:`TASK_INFO` entries (T,) it reports."""
        task = {k: np.asarray(v, dtype=np.float32) for k, v in self.task_info.items()}
        return {
            **task,
            "forces": np.asarray(self.forces, dtype=np.float32).reshape(-1, self.n_taxels),
            "actions": np.asarray(self.actions, dtype=np.float32).reshape(-1, self.n_dof),
            "goal_dist": np.asarray(self.goal_dist, dtype=np.float32),
            "unsensed": np.asarray(self.unsensed, dtype=np.float32),
            "link_force": np.asarray(self.link_force, dtype=np.float32).reshape(
                -1, len(self.link_names), 2
            ),
        }


def run_episode(
    env,
    controller,
    seed: int,
    record_frames: bool = False,
    on_step: Callable[[int, object, object], None] | None = None,
    on_observation: Callable[[TensorDictBase], object] | None = None,
) -> EpisodeTrace:
    """Run one seeded episode to success or timeout.

    ``on_step(t, td, controller)`` (e.g. :meth:`tactic.eval.rerun_log.RerunLogger.episode`)
    is called at each step with the observation ``o_t`` holding its chosen action, before the
    env executes it. ``on_observation`` is called with the reset's observation and then each
    step's (an :class:`~tactic.eval.video.EpisodeVideo`'s ``add``), after the step, so it cannot
    change what the controller sees. ``record_frames`` keeps the observation camera's RGB
    frames in the trace.
    """
    task = env.task
    env.set_seed(seed)
    td = env.reset()
    goal = env.goal_observation() if controller.needs_goal_observation else None
    controller.reset(goal_observation=goal)
    tr = EpisodeTrace(seed=seed, n_taxels=task.n_taxels, n_dof=task.n_dof)
    skin = getattr(env, "skin", None)
    arm = np.flatnonzero(skin.is_robot) if skin is not None else np.zeros(0, dtype=int)
    tr.link_names = tuple(env.model.body(int(b)).name for b in arm)
    if on_observation is not None:
        on_observation(td)
    while True:
        t = time.perf_counter()
        controller(td)
        tr.plan_ms.append((time.perf_counter() - t) * 1e3)
        tr.actions.append(td.get(keys.ACTION).cpu().numpy().copy())
        if on_step is not None:
            on_step(tr.steps, td, controller)
        out = env.step(td)["next"]
        tr.forces.append(out.get(keys.TACTILE).cpu().numpy())
        tr.goal_dist.append(float(out.get(keys.GOAL_DIST)))
        tr.unsensed.append(float(out.get(keys.UNSENSED_FORCE)))
        if len(arm):
            tr.link_force.append(skin.body_force[arm].copy())
        for name, key in TASK_INFO.items():
            if key in out.keys(True):
                tr.task_info.setdefault(name, []).append(float(out.get(key)))
        if record_frames and keys.RGB in out.keys(True):
            tr.frames.append(out.get(keys.RGB).cpu().numpy())
        if on_observation is not None:
            on_observation(out)
        tr.steps += 1
        if out.get(keys.DONE).item():
            tr.success = bool(out.get(keys.SUCCESS).item())
            return tr
        td = out


def episode_record(tr: EpisodeTrace, dt: float, f_safe: float, f_min: float | None = None) -> dict:
    """The per-episode row of ``episodes.csv``: dt s control period, f_safe N (FV metric),
    f_min N (the bottom of a wipe band).

    A value that does not exist is ``None`` (JSON ``null``): the time to completion of an
    episode that did not succeed, the last goal distance or planning time of one with no
    step. A task with a person adds ``coverage`` (the final wipe coverage) and the entries of
    :func:`~tactic.eval.metrics.person_force_metrics`.
    """
    a = tr.arrays()
    per_link = a["link_force"].astype(np.float64).sum(0)  # (n_links, 2) N summed over steps
    total = float(per_link.sum())
    skip = round(1.0 / dt)  # the first second: the start from rest
    return {
        "seed": tr.seed,
        "success": tr.success,
        "steps": tr.steps,
        "ttc_s": tr.steps * dt if tr.success else None,
        "fv": force_violations(a["forces"], f_safe),
        "fv_all": link_force_violations(a["link_force"], f_safe),
        "jerk": mean_jerk(a["actions"], dt),
        "jerk_after_1s": mean_jerk(a["actions"][skip:], dt),
        "action_mag": mean_action_magnitude(a["actions"]),
        "max_force": float(a["forces"].max()) if len(a["forces"]) else 0.0,
        "max_unsensed": float(a["unsensed"].max()) if len(a["unsensed"]) else 0.0,
        "final_goal_dist": float(a["goal_dist"][-1]) if len(a["goal_dist"]) else None,
        "plan_ms_median": float(np.median(tr.plan_ms)) if tr.plan_ms else None,
        "contact_force_Ns": total * dt,  # N s: the impulse of all arm contact
        "sensed_share": float(per_link[:, 0].sum() / total) if total > 0 else None,
        # N s per link that carried force: [sensed, unsensed] (pooled by summarize)
        "link_force_Ns": {
            n: [float(s * dt), float(u * dt)]
            for n, (s, u) in zip(tr.link_names, per_link, strict=True)
            if s + u > 0
        },
        **_person_record(a, f_safe, f_min),
    }


def _person_record(a: dict, f_safe: float, f_min: float | None) -> dict:
    """The wipe and person-force entries of a record, for a task that reports them."""
    if "coverage" not in a:
        return {}
    cov = a["coverage"]
    out = {"coverage": float(cov[-1]) if len(cov) else 0.0}
    if "person_force" in a and "tool_force" in a:
        out.update(person_force_metrics(a["person_force"], a["tool_force"], f_safe, f_min))
    return out


def save_trace(tr: EpisodeTrace, path: Path) -> None:
    """The episode's arrays as a compressed ``.npz``, written atomically."""
    from tactic.eval.files import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **tr.arrays(), success=tr.success, seed=tr.seed)


def torch_threads(n: int | None) -> None:
    if n:
        torch.set_num_threads(n)


class EpisodeFileError(RuntimeError):
    """A finished episode's record cannot be reused: unreadable, or run with other settings.

    ``path`` is the record; ``reason`` says what is wrong with it.
    """

    def __init__(self, path: Path, reason: str) -> None:
        self.path, self.reason = Path(path), reason
        super().__init__(f"{path}: {reason}")


@dataclass(frozen=True)
class EpisodeJob:
    """One seeded episode of one controller on one task, and where its files go.

    Results land in ``out/episodes/<label>/<seed>.json`` (+ ``.npz`` trace), both written
    atomically; a job whose JSON exists is finished (resumable runs skip it) provided the
    record's ``provenance`` (:mod:`tactic.eval.provenance`) equals this job's.
    ``plot``/``video`` also write the force plot / mp4 (:mod:`tactic.eval.video`, with its
    png still) of this episode next to ``out``; ``video_size`` is the third-person view's
    (width, height) in px.
    ``checkpoints`` are ``make_controller`` keywords (checkpoint files); ``overrides`` planner
    settings (:mod:`tactic.planners.overrides`).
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
    video_size: tuple[int, int] = (854, 480)
    overrides: tuple[tuple[str, object], ...] = ()
    provenance: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def path(self) -> Path:
        return Path(self.out) / "episodes" / self.label / f"{self.seed}.json"

    def record(self) -> dict | None:
        """The finished record, or None if the episode has not run.

        Raises:
            EpisodeFileError: the record is unreadable (a truncated or edited file), or was
                produced with other settings than this job's (it says which differ).
        """
        from tactic.eval.provenance import differences

        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        try:
            rec = json.loads(text)
            if not isinstance(rec, dict) or "success" not in rec or "steps" not in rec:
                raise ValueError("not an episode record")
        except ValueError as e:  # json.JSONDecodeError is a ValueError
            raise EpisodeFileError(self.path, f"unreadable episode record ({e})") from None
        if self.provenance:
            diff = differences(rec.get("provenance"), self.provenance)
            if diff:
                raise EpisodeFileError(self.path, "run with other settings: " + "; ".join(diff))
        return rec

    def done(self) -> dict | None:
        """The finished row (without its provenance), or None; see :meth:`record`."""
        rec = self.record()
        if rec is None:
            return None
        return {k: v for k, v in rec.items() if k != "provenance"}


# per process: the controller and env of the last job's (task, controller), reused by the
# next job of the same pair (jobs are queued grouped, so a worker rarely rebuilds)
_LOADED: dict[tuple, tuple] = {}


def _loaded(job: EpisodeJob):
    from tactic.envs import make
    from tactic.planners.controller import CONTROLLERS, make_controller
    from tactic.planners.overrides import override_options

    key = (job.task, job.controller, job.env_kwargs, job.checkpoints, job.overrides)
    if key not in _LOADED:
        for _, env in _LOADED.values():
            env.close()
        _LOADED.clear()
        images = CONTROLLERS[job.controller].uses_images
        env = make(job.task, seed=job.seed, images=images, **dict(job.env_kwargs))
        options = {**dict(job.checkpoints), **override_options(job.overrides)}
        ctrl = make_controller(job.controller, task=env.task, **options)
        _LOADED[key] = (ctrl, env)
    return _LOADED[key]


@dataclass
class JobResult:
    """What a finished episode job hands back before anything is written: its row of
    ``episodes.csv``, its trace, and the task's control period (s) and F_safe (N)."""

    row: dict
    trace: EpisodeTrace
    control_dt: float
    f_safe: float


def execute_job(job: EpisodeJob) -> JobResult:
    """Run one episode job; writes nothing but the streamed video (a Ray task runs this, the
    driver writes the record files with :func:`write_job`)."""
    ctrl, env = _loaded(job)
    task = env.task
    video = None
    if job.video:
        from tactic.envs.view import ViewConfig
        from tactic.eval.video import EpisodeVideo

        out = Path(job.out)
        out.mkdir(parents=True, exist_ok=True)
        w, h = job.video_size
        title = f"{job.label} on {job.task}, seed {job.seed}"
        video = EpisodeVideo(env, out / f"{job.label}_seed{job.seed}.mp4",
                             ViewConfig(width=w, height=h, **env.view_camera), title)  # fmt: skip
    t0 = time.perf_counter()
    try:
        tr = run_episode(env, ctrl, job.seed,
                         on_observation=None if video is None else video.add)  # fmt: skip
    except BaseException:
        if video is not None:
            video.abort()
        raise
    wall = time.perf_counter() - t0  # the video's rendering included when recording
    if video is not None:
        video.close()
    row = {
        "controller": job.label,
        "task": job.task,
        **episode_record(tr, task.control_dt, task.f_safe, task.f_min),
        "wall_s": wall,
    }
    return JobResult(row, tr, task.control_dt, task.f_safe)


def write_job(job: EpisodeJob, res: JobResult) -> dict:
    """Write a finished job's trace (and plot) and, last, its JSON; returns the row."""
    from tactic.eval.files import write_json_atomic
    from tactic.eval.report import plot_episode

    tr = res.trace
    job.path.parent.mkdir(parents=True, exist_ok=True)
    out = Path(job.out)
    stem = f"{job.label}_seed{job.seed}"
    if job.plot:
        title = f"{job.label}, {job.task} seed {job.seed}"
        plot_episode(tr.arrays(), res.control_dt, res.f_safe, out / f"{stem}_forces.png",
                     title=title)  # fmt: skip
    save_trace(tr, job.path.with_suffix(".npz"))
    # last: its existence marks the job finished
    write_json_atomic(job.path, {**res.row, "provenance": job.provenance})
    return res.row


def run_job(job: EpisodeJob) -> dict:
    """Run one episode job, write its JSON / trace (and plot / video), return its row."""
    return write_job(job, execute_job(job))


def ray_job(item: tuple[EpisodeJob, int]) -> JobResult:
    """The Ray task of one episode: ``(job, torch threads)`` -> its result (unwritten)."""
    job, threads = item
    os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported in this worker
    torch.set_num_threads(threads)
    return execute_job(job)


def _init_worker(threads: int) -> None:
    torch.set_num_threads(threads)
    logging.basicConfig(level=logging.WARNING)


def run_jobs(
    jobs: Iterable[EpisodeJob],
    workers: int = 1,
    threads: int = 1,
    on_done: Callable[[EpisodeJob, dict], None] | None = None,
    ray: RayConfig | None = None,
) -> list[dict]:
    """Run episode jobs in this process (``workers <= 1``), in worker processes, or as Ray
    tasks (``ray`` given).

    Workers are ``spawn``ed (:func:`tactic.eval.pool.run_pool`), each with ``threads`` torch
    threads; with ``ray`` every job is one Ray task (:func:`tactic.ray_pool.run_ray`) with
    ``ray.cpus`` threads, and this process writes its files (:func:`write_job`). Results are
    identical to a serial run because every episode resets the controller and seeds the
    env. ``on_done(job, row)`` is called in this process as each job finishes (progress
    bars). Returns the rows in job order.

    Raises:
        tactic.eval.pool.Interrupted: SIGINT / SIGTERM inside
            :func:`tactic.eval.pool.stop_on_signals`; the finished jobs' files are complete,
            queued jobs did not start and the workers (or Ray tasks) are stopped.
    """
    jobs = list(jobs)
    rows: dict[int, dict] = {}
    if ray is not None:
        from tactic.ray_pool import run_ray

        def written(i: int, res: JobResult) -> None:
            rows[i] = write_job(jobs[i], res)
            if on_done:
                on_done(jobs[i], rows[i])

        run_ray(ray_job, [(j, ray.threads) for j in jobs], written, ray)
        return [rows[i] for i in range(len(jobs))]
    if workers <= 1:
        for i, job in enumerate(jobs):
            rows[i] = run_job(job)
            if on_done:
                on_done(job, rows[i])
        return [rows[i] for i in range(len(jobs))]
    from tactic.eval.pool import run_pool

    def done(i: int, row: dict) -> None:
        rows[i] = row
        if on_done:
            on_done(jobs[i], row)

    run_pool(run_job, jobs, workers, done, initializer=_init_worker, initargs=(threads,))
    return [rows[i] for i in range(len(jobs))]
