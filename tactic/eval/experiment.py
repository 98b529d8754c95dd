"""One ``tactic eval`` run: episode jobs for runs x seeds, resume, the summary files.

The steps, each a function so that the CLI stays thin and tests can drive them:

1. :func:`prepare_jobs`: the task spec of each task, a fail-fast build of each controller
   (a missing checkpoint stops the run before any episode, or skips that controller in a
   suite), the checkpoint hashes, and one :class:`~tactic.eval.runner.EpisodeJob` per
   (run, seed) carrying its provenance.
2. :func:`pending_jobs`: which jobs still have to run. A finished record is reused only if
   its provenance matches; a stale or unreadable one is an error (:class:`StaleResults`)
   unless ``overwrite_stale`` reruns it. Temporary files of dead writers are removed.
3. :func:`tactic.eval.runner.run_jobs` runs them (the CLI adds progress bars).
4. :func:`write_summary`: ``results.json``, ``episodes.csv`` of the finished episodes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from tactic.eval.runner import EpisodeFileError, EpisodeJob
from tactic.eval.suites import Run

log = logging.getLogger(__name__)


def controller_checkpoints(name: str, checkpoints: dict[str, str]) -> dict[str, str]:
    """The checkpoint keywords of ``checkpoints`` that controller ``name`` takes.

    A kinematic controller takes no world model, draft or value; ``tactic-notac`` no draft
    (none is distilled from its model); ``tactic-novalue`` no value. Run side by side in a
    suite, each gets those it uses (:func:`unused_checkpoints` finds options none uses).
    """
    from tactic.planners.controller import CONTROLLERS

    accepted = CONTROLLERS.entry(name).accepted()
    if accepted is None:  # a builder taking **options: it checks them itself
        return dict(checkpoints)
    return {k: v for k, v in checkpoints.items() if k in accepted}


def unused_checkpoints(controllers: list[str], checkpoints: dict[str, str]) -> list[str]:
    """The keywords of ``checkpoints`` that none of ``controllers`` takes."""
    used = set()
    for name in controllers:
        used |= set(controller_checkpoints(name, checkpoints))
    return [k for k in checkpoints if k not in used]


@dataclass
class PreparedRun:
    """The jobs of a run, and the runs that could not be prepared (label -> reason)."""

    jobs: list[EpisodeJob]
    missing: dict[str, str] = field(default_factory=dict)
    tasks: dict = field(default_factory=dict)  # task name -> TaskSpec


def prepare_jobs(
    runs: list[Run],
    out: str | Path,
    seeds: list[int],
    max_steps: int | None = None,
    checkpoints: dict[str, str] | None = None,
    video: bool = False,
    skip_missing: bool = False,
    env_options: dict | None = None,
    video_size: tuple[int, int] = (854, 480),
    overrides: tuple = (),
) -> PreparedRun:
    """Episode jobs for every run and seed, with their provenance.

    Args:
        runs: (label, task, controller) rows.
        out: the run folder.
        seeds: episode seeds.
        max_steps: episode cap (None: the task's).
        checkpoints: ``make_controller`` checkpoint keywords (``world_model``, ``draft``,
            ``value``, ``self_collision``); each controller gets those it uses.
        video: record the first episode of every controller as mp4
            (:mod:`tactic.eval.video`); ``video_size``: its third-person view, (W, H) px.
        env_options: other keywords of the task's constructor (e.g. ``skin_layout``).
        overrides: planner settings (:func:`tactic.planners.overrides.parse_overrides`); each
            controller gets those of the sections it takes, recorded in its provenance.
        skip_missing: a controller whose checkpoint is not found, or does not fit the task
            (e.g. a world model trained on another skin), is left out (recorded in
            ``missing``) instead of stopping the run (suites).

    Raises:
        FileNotFoundError: a checkpoint is missing and ``skip_missing`` is False.
    """
    from tactic.envs import make
    from tactic.eval.provenance import checkpoint_files, episode_provenance, sha256_file
    from tactic.planners.controller import CONTROLLERS, make_controller
    from tactic.planners.overrides import applicable, merged, override_options

    checkpoints = dict(checkpoints or {})
    env_kwargs = (("max_steps", max_steps),) if max_steps else ()
    env_kwargs += tuple(sorted((env_options or {}).items()))
    prepared = PreparedRun(jobs=[])
    for task in dict.fromkeys(r.task for r in runs):
        env = make(task, seed=seeds[0], images=False, **dict(env_kwargs))
        prepared.tasks[task] = env.task
        env.close()
    built: dict[str, dict[str, str]] = {}  # controller -> checkpoint hashes
    for run in runs:
        spec = prepared.tasks[run.task]
        ckpts = controller_checkpoints(run.controller, checkpoints)
        # the task's tuned settings with --set on top: what the controller is built with
        own = applicable(run.controller, merged(spec.planner, tuple(overrides)))
        if run.controller not in built:
            try:  # fail fast on a missing checkpoint, before any worker starts
                make_controller(run.controller, task=spec, **ckpts, **override_options(own))
            except (FileNotFoundError, ValueError) as e:  # missing, or made for another task
                if not skip_missing:
                    raise
                log.error("%s skipped: %s", run.label, e)
                prepared.missing[run.label] = str(e)
                continue
            roles = CONTROLLERS.entry(run.controller).meta.get("checkpoint_roles")
            files = checkpoint_files(CONTROLLERS[run.controller].uses_images, ckpts, spec.robot,
                                     group=spec.checkpoints, roles=roles)  # fmt: skip
            built[run.controller] = {role: sha256_file(p) for role, p in files.items()}
        env_options = {k: v for k, v in env_kwargs if k != "max_steps"}
        for i, seed in enumerate(seeds):
            prov = episode_provenance(run.task, run.controller, seed, spec.max_steps,
                                      env_options, built[run.controller], own)  # fmt: skip
            prepared.jobs.append(
                EpisodeJob(
                    run.task,
                    run.controller,
                    seed,
                    str(out),
                    run.label,
                    env_kwargs,
                    tuple(sorted(ckpts.items())),
                    plot=i == 0,
                    video=video and i == 0,
                    video_size=tuple(video_size),
                    overrides=own,
                    provenance=prov,
                )
            )
    return prepared


class StaleResults(RuntimeError):
    """Finished episode records in the run folder cannot be reused (``errors``, one each)."""

    def __init__(self, errors: list[EpisodeFileError]) -> None:
        self.errors = errors
        first = errors[0]
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        super().__init__(
            f"{len(errors)} finished episode(s) cannot be reused: {first}{more}; rerun them "
            f"with --overwrite-stale, or choose another --out"
        )


def pending_jobs(jobs: list[EpisodeJob], overwrite_stale: bool = False) -> list[EpisodeJob]:
    """The jobs that still have to run.

    Temporary files left by dead writers under ``episodes/`` are removed; those of a live
    process (an orphan of a killed run still finishing an episode) are left alone, since
    every write is an atomic rename.

    Raises:
        StaleResults: a finished record is unreadable or was run with other settings, and
            ``overwrite_stale`` is False (with it, such episodes are rerun and replaced).
    """
    from tactic.eval.files import temp_files

    for out in dict.fromkeys(Path(j.out) / "episodes" for j in jobs):
        dead, live = temp_files(out)
        for p in dead:
            p.unlink(missing_ok=True)
        for p, pid in live:
            log.warning("%s is being written by live process %d (an earlier run?)", p, pid)
    todo, stale = [], []
    for job in jobs:
        try:
            if job.record() is None:
                todo.append(job)
        except EpisodeFileError as e:
            stale.append(e)
            todo.append(job)
    if stale and not overwrite_stale:
        raise StaleResults(stale)
    for e in stale:
        log.warning("rerunning %s (%s)", e.path, e.reason)
    return todo


def finished_rows(runs: list[Run], jobs: list[EpisodeJob], missing: dict[str, str]):
    """Rows of the finished episodes per label (labels with none are left out)."""
    rows: dict[str, list[dict]] = {}
    for run in runs:
        if run.label in missing:
            continue
        done = [r for r in (j.done() for j in jobs if j.label == run.label) if r is not None]
        if done:
            rows[run.label] = done
    return rows


def write_summary(
    out: str | Path,
    rows: dict[str, list[dict]],
    base_task: str,
    seeds: list[int],
    command: str,
    interrupted: str | None = None,
) -> dict:
    """Write ``results.json`` and ``episodes.csv``; returns the per-label summary.

    ``interrupted`` (a signal name) marks a run stopped before all episodes finished:
    the summary then covers the finished ones.
    """
    from tactic.eval.metrics import summarize
    from tactic.eval.report import write_csv, write_json

    out = Path(out)
    summary = {label: summarize(r) for label, r in rows.items()}
    write_csv(out / "episodes.csv", [r for rs in rows.values() for r in rs])
    results = {"task": base_task, "seeds": seeds, "controllers": summary, "command": command}
    if interrupted:
        results["interrupted"] = interrupted
    write_json(out / "results.json", results)
    return summary
