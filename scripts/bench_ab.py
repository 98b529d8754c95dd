"""Before/after timing of one planning step: a git ref against the working tree, interleaved.

This machine class drifts 10-30 % in speed from minute to minute, so two benchmark runs
made one after the other cannot show a 10 % change. This script exports ``--ref`` from git
into a temporary directory under another package name (``tactic_ref``), imports both
versions into one process and alternates their planning steps call by call on the same
problem, so both see the same machine. It prints JSON: the median step of each version per
size and contact count, and the ratio new / ref.

    OMP_NUM_THREADS=1 python scripts/bench_ab.py --ref bf8f8be
    OMP_NUM_THREADS=1 python scripts/bench_ab.py --ref HEAD~3 --sizes 100 8 --repeats 500
    OMP_NUM_THREADS=1 python scripts/bench_ab.py --ref bf8f8be --kinematics

``--kinematics`` times the robot's batched kinematics instead (end-effector pose, the
rollout's planning kinematics with two frozen-normal contacts, positions + normals +
Jacobians of two taxels) on (N * H, 7) random configurations.

``--count-ops`` counts the top-level tensor ops of one planning step instead (torch
profiler; ops called inside other ops are not counted), which unlike time does not drift.

``--replay CONTROLLER`` checks that a change kept the math: one Maze episode is driven by
the new controller and every observation is also fed to the ref's, and the largest action
difference per step is printed. Learned controllers need ``tactic/models`` unchanged since
the ref (their checkpoints name the ``tactic.models`` classes, which both versions then
share).

    OMP_NUM_THREADS=1 python scripts/bench_ab.py --ref bf8f8be --replay tactic --steps 40
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import re
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def export_ref(ref: str, dest: Path) -> str:
    """Export ``tactic/`` at ``ref`` into ``dest/tactic_ref`` with its imports renamed."""
    archive = dest / "ref.tar"
    with open(archive, "wb") as fh:
        subprocess.run(["git", "archive", ref, "tactic"], cwd=ROOT, stdout=fh, check=True)
    with tarfile.open(archive) as tar:
        if hasattr(tarfile, "data_filter"):  # Python >= 3.11.4 / 3.12
            tar.extractall(dest, filter="data")
        else:  # our own git archive of tactic/ only
            tar.extractall(dest)
    pkg = dest / "tactic_ref"
    (dest / "tactic").rename(pkg)
    (dest / "checkpoints").symlink_to(ROOT / "checkpoints")  # shipped weights, shared
    bare = re.compile(r"^(\s*)import tactic$", re.M)  # keeps the name: tactic.__file__ etc.
    pattern = re.compile(r"\b(from|import) tactic(?=[.\s])")
    for path in pkg.rglob("*.py"):
        text = bare.sub(r"\1import tactic_ref as tactic", path.read_text())
        path.write_text(pattern.sub(r"\1 tactic_ref", text))
    sha = subprocess.run(
        ["git", "rev-parse", "--short", ref], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    return sha


def bench_module(pkg: str):
    """The planner benchmark module of ``pkg``: ``bench.planner`` (``planners.bench`` in
    versions before the one ``tactic/bench`` package)."""
    for name in (f"{pkg}.bench.planner", f"{pkg}.planners.bench"):
        if importlib.util.find_spec(name.rsplit(".", 1)[0]) and importlib.util.find_spec(name):
            return importlib.import_module(name)
    raise ModuleNotFoundError(f"{pkg} has neither bench.planner nor planners.bench")


def build(pkg: str, n: int, h: int, contacts: int):
    """A TACTIC-K planner and the benchmark state of ``pkg``'s planner benchmark."""
    bench = bench_module(pkg)
    mppi = importlib.import_module(f"{pkg}.planners.mppi")
    rollout = importlib.import_module(f"{pkg}.planners.rollout")
    costs = importlib.import_module(f"{pkg}.planners.costs")
    robots = importlib.import_module(f"{pkg}.robots")
    robot = robots.load_robot("kinova3").float()
    forces = torch.zeros(robot.n_taxels)
    if contacts:
        forces[[3, 8][:contacts]] = 20.0  # above F_safe: shaping and the QP both run
    state = bench.reaching_problem(robot, forces)
    cfg = mppi.MPPIConfig(n_particles=n, horizon=h)
    planner = mppi.MPPI(
        robot, rollout.KinematicRollout(robot, cfg.dt), costs.KinematicCost(robot), cfg
    )
    return planner, state


def _report(head: dict, ref_ms: float, new_ms: float) -> dict:
    """One result row (also printed to stderr as it comes)."""
    row = {
        **head,
        "ref_median_ms": round(ref_ms, 3),
        "new_median_ms": round(new_ms, 3),
        "ratio_new_over_ref": round(new_ms / ref_ms, 3),
    }
    print(json.dumps(row), file=sys.stderr, flush=True)
    return row


def _interleave(fns: dict, reps: int) -> dict[str, float]:
    """Median seconds of each function, called in alternating order ``reps`` times."""
    times = {k: [] for k in fns}
    names = list(fns)
    for i in range(reps):
        for name in names if i % 2 else names[::-1]:
            t = time.perf_counter()
            fns[name]()
            times[name].append(time.perf_counter() - t)
    return {k: float(np.median(v)) for k, v in times.items()}


def compare_kinematics(sizes, repeats: int) -> list[dict]:
    rows = []
    robots = {
        pkg: importlib.import_module(f"{pkg}.robots").load_robot("kinova3").float()
        for pkg in ("tactic_ref", "tactic")
    }
    idx, normals = torch.tensor([3, 8]), torch.nn.functional.normalize(torch.randn(2, 3), dim=-1)
    for n, h in sizes:
        q = torch.randn(n * h, 7)
        reps = max(20, repeats * 800 // (n * h)) if n * h > 800 else repeats
        ops = {
            "ee_pose": lambda r, q=q: r.ee_pose(q),
            "planning_kinematics_2": lambda r, q=q: r.planning_kinematics(q, idx, normals),
            "taxel_kinematics_2": lambda r, q=q: r.taxel_kinematics(q, idx),
        }
        for op, fn in ops.items():
            med = _interleave({k: (lambda r=r, fn=fn: fn(r)) for k, r in robots.items()}, reps)
            ref_ms, new_ms = med["tactic_ref"] * 1e3, med["tactic"] * 1e3
            head = {"op": op, "batch": [n, h], "calls_each": reps}
            rows.append(_report(head, ref_ms, new_ms))
    return rows


def replay(name: str, steps: int, seed: int, ref: str) -> dict:
    """Largest |a_new - a_ref| per step along one episode driven by the new controller."""
    from tactic.envs import make
    from tactic.planners.controller import CONTROLLERS, make_controller

    unchanged = subprocess.run(["git", "diff", "--quiet", ref, "--", "tactic/models"], cwd=ROOT)
    if unchanged.returncode == 0:  # share the model classes so the checkpoints load
        import pkgutil

        import tactic.models

        names = ["tactic.models"] + [
            f"tactic.models.{m.name}" for m in pkgutil.iter_modules(tactic.models.__path__)
        ]
        for mod in names:
            sys.modules[mod.replace("tactic.", "tactic_ref.", 1)] = importlib.import_module(mod)
    elif CONTROLLERS[name].uses_images:
        raise SystemExit(f"tactic/models changed since {ref}: learned controllers cannot share")
    old_ctrl = importlib.import_module("tactic_ref.planners.controller")
    new, old = make_controller(name), old_ctrl.make_controller(name)
    env = make("maze", seed=seed, images=CONTROLLERS[name].uses_images)
    env.set_seed(seed)
    td = env.reset()
    goal = env.goal_observation() if new.needs_goal_observation else None
    new.reset(goal)
    old.reset(goal)
    diffs = []
    for _ in range(steps):
        a_new = new(td.clone()).get("action")
        a_old = old(td.clone()).get("action")
        diffs.append(float((a_new - a_old).abs().max()))
        td.set("action", a_new)
        td = env.step(td)["next"]
        if td.get("done").item():
            break
    env.close()
    return {"controller": name, "seed": seed, "max_abs_action_diff_per_step": diffs}


def count_ops(sizes) -> list[dict]:
    """Top-level aten ops per planning step of each version (mean over 5 steps)."""
    from torch.profiler import ProfilerActivity, profile

    rows = []
    for n, h in sizes:
        for contacts in (0, 2):
            row = {"n_particles": n, "horizon": h, "active_contacts": contacts}
            for key, pkg in (("ref_ops", "tactic_ref"), ("new_ops", "tactic")):
                planner, state = build(pkg, n, h, contacts)
                for _ in range(5):
                    planner.plan(state)
                with profile(activities=[ProfilerActivity.CPU]) as prof:
                    for _ in range(5):
                        planner.plan(state)
                top = 0
                for e in prof.events():
                    parent = e.cpu_parent
                    while parent is not None and not parent.name.startswith("aten::"):
                        parent = parent.cpu_parent
                    top += e.name.startswith("aten::") and parent is None
                row[key] = top / 5
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def compare(sizes, repeats: int) -> list[dict]:
    rows = []
    for n, h in sizes:
        for contacts in (0, 2):
            pair = {
                "ref": build("tactic_ref", n, h, contacts),
                "new": build("tactic", n, h, contacts),
            }
            for planner, state in pair.values():
                for _ in range(10):
                    planner.plan(state)
            reps = max(20, repeats * 800 // (n * h)) if n * h > 800 else repeats
            fns = {k: (lambda p=p, s=s: p.plan(s)) for k, (p, s) in pair.items()}
            med = _interleave(fns, reps)
            ref_ms, new_ms = med["ref"] * 1e3, med["new"] * 1e3
            head = {"n_particles": n, "horizon": h, "active_contacts": contacts}
            rows.append(_report({**head, "steps_each": reps}, ref_ms, new_ms))
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", required=True, help="git ref to compare the working tree against")
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 8, 1000, 30], help="pairs N H")
    ap.add_argument("--repeats", type=int, default=300, help="steps per version at 100 x 8")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--kinematics", action="store_true", help="time the robot kinematics")
    ap.add_argument("--count-ops", action="store_true", help="count tensor ops per step")
    ap.add_argument("--replay", metavar="CONTROLLER", help="compare actions along an episode")
    ap.add_argument("--steps", type=int, default=40, help="episode steps of --replay")
    ap.add_argument("--seed", type=int, default=1, help="Maze seed of --replay")
    args = ap.parse_args(argv)
    if len(args.sizes) % 2:
        ap.error("--sizes takes pairs N H")
    torch.set_num_threads(args.threads)
    sizes = list(zip(args.sizes[::2], args.sizes[1::2], strict=True))
    with tempfile.TemporaryDirectory() as tmp:
        sha = export_ref(args.ref, Path(tmp))
        sys.path.insert(0, tmp)
        if args.replay:
            rows = [replay(args.replay, args.steps, args.seed, args.ref)]
        elif args.count_ops:
            rows = count_ops(sizes)
        else:
            rows = (compare_kinematics if args.kinematics else compare)(sizes, args.repeats)
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    dirty = bool(
        subprocess.run(
            ["git", "status", "--porcelain", "tactic"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    )
    out = {
        "benchmark": "replay_ab"
        if args.replay
        else "kinematics_ab"
        if args.kinematics
        else "planner_ab",
        "ref": sha,
        "new": head + ("+dirty" if dirty else ""),
        "torch_threads": args.threads,
        "results": rows,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
