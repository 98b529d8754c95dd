"""Experiment suites: the paper's tables as named lists of compared controllers.

A suite is registered in :data:`SUITES` as a function returning its tables; ``tactic eval
--suite NAME`` runs every controller of every table once (a controller shared by tables runs
once) and :func:`suite_report` writes ``report.md`` with one table per paper table.

Examples:
    >>> from tactic.eval.suites import SUITES, suite_runs
    >>> "maze-ablations" in SUITES
    True
    >>> runs = suite_runs("maze-ablations", base_task="maze")
    >>> runs[0].label, runs[-1].label
    ('tactic-notacnomask', 'tactic@maze-dynamic')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from tactic.registry import Registry


@dataclass(frozen=True)
class SuiteTable:
    """One table of a suite: a title and the controllers it compares on one task.

    ``task`` None means the run's ``--task``; ``"{base}"`` in it is replaced by that task
    (``"{base}-dynamic"``: the dynamic variant of whichever Maze the run uses).
    """

    title: str
    controllers: tuple[str, ...]
    task: str | None = None


class Run(NamedTuple):
    """One row of a run: its label in the tables and files, its task and controller."""

    label: str
    task: str
    controller: str


SUITES: Registry[list[SuiteTable]] = Registry("suite")


@SUITES.register("maze-ablations", description="the paper's simulation study: six ablation tables")
def maze_ablations() -> list[SuiteTable]:
    """The paper's simulation tables (3D Maze) and the dynamic Maze."""
    return [
        SuiteTable(
            "Contact-centric representation (paper: NoTacNoMask / NoTac / TACTIC)",
            ("tactic-notacnomask", "tactic-notac", "tactic"),
        ),
        SuiteTable("Contact-aware sampling (paper: NoCaSa / TACTIC)", ("tactic-nocasa", "tactic")),
        SuiteTable(
            "Latent / kinematic / hybrid rollouts (paper: TACTIC-L / TACTIC-K / TACTIC)",
            ("tactic-l", "tactic-k", "tactic"),
        ),
        SuiteTable(
            "Safety QP (paper: contact-aware vs contact-aware + QP)", ("tactic-noqp", "tactic")
        ),
        SuiteTable(
            "Terminal value (paper: without / with the value function)",
            ("tactic-novalue", "tactic"),
        ),
        SuiteTable(
            "Dynamic Maze (moving poles): TACTIC-K / TACTIC",
            ("tactic-k", "tactic"),
            "{base}-dynamic",
        ),
    ]


def run_label(controller: str, task: str, base_task: str) -> str:
    """Rows of the base task are labelled by the controller, others ``<controller>@<task>``."""
    return controller if task == base_task else f"{controller}@{task}"


def table_task(table: SuiteTable, base_task: str) -> str:
    """The task a table runs on, for a run on ``base_task``."""
    return table.task.format(base=base_task) if table.task else base_task


def suite_runs(name: str, base_task: str = "maze") -> list[Run]:
    """Every (label, task, controller) of suite ``name``, each once, in table order.

    Raises:
        KeyError: for an unknown suite, listing the known ones.
    """
    runs = []
    for table in SUITES.make(name):
        task = table_task(table, base_task)
        runs += [Run(run_label(c, task, base_task), task, c) for c in table.controllers]
    return list(dict.fromkeys(runs))


def suite_report(
    suite: str,
    summary: dict[str, dict],
    missing: dict[str, str],
    argv: list[str] | None,
    base_task: str = "maze",
) -> str:
    """``report.md`` of a suite run: a markdown table per paper table and the cost of the run.

    Args:
        suite: registered suite name.
        summary: label -> :func:`tactic.eval.metrics.summarize` of its episodes.
        missing: label -> why it did not run (a checkpoint not found).
        argv: the command's arguments (quoted in the report).
        base_task: the run's ``--task``.
    """
    from tactic.eval.report import link_share_table, markdown_table

    lines = [f"# {suite}", "", "Command: `tactic eval " + " ".join(argv or []) + "`", ""]
    for table in SUITES.make(suite):
        lines += [f"## {table.title}", ""]
        task = table_task(table, base_task)
        labels = [run_label(c, task, base_task) for c in table.controllers]
        have = {n: summary[n] for n in labels if n in summary}
        if have:
            lines += [markdown_table(have), ""]
            shares = link_share_table(have)
            if shares:
                lines += [
                    "Where the contact force went: % of the arm's contact impulse per link "
                    "(in parentheses, % of that link's force a pad sensed).",
                    "",
                    shares,
                    "",
                ]
        for n in labels:
            if n in missing:
                lines += [f"- **{n} not run**: {missing[n]}"]
        lines.append("")
    lines += [
        "## Cost of the run",
        "",
        "Control steps per wall-clock second of one worker (planning, simulation and, for "
        "image-based variants, rendering), and the summed episode time.",
        "",
        "| controller | steps/s | episode time (min) |",
        "|---|---|---|",
    ]
    for n, s in summary.items():
        if "steps_per_s" in s:
            lines.append(f"| {n} | {s['steps_per_s']:.1f} | {s['wall_s'] / 60:.1f} |")
    return "\n".join(lines) + "\n"


@SUITES.register(
    "maze-sanity", description="does the task need the method? sanity baselines beside TACTIC-K"
)
def maze_sanity() -> list[SuiteTable]:
    """Trivial controllers beside the kinematic planner and its ablations (issue: a task
    that a P-controller solves proves nothing)."""
    return [
        SuiteTable(
            "Sanity baselines (no planning, no contact handling) and TACTIC-K",
            ("joint-p", "straight-ee", "tactic-k", "tactic-k-nocasa", "tactic-k-noqp"),
        ),
    ]


@SUITES.register(
    "reach-hybrid",
    description="a pretrained world model with and without the kinematic goal cost (Reach)",
)
def reach_hybrid() -> list[SuiteTable]:
    """The paper's hybrid V-JEPA 2 experiment on Tabletop Reach: the V-JEPA 2-AC predictor
    planned on its latent goal cost alone and with the end-effector goal cost added
    (:class:`~tactic.planners.hybrid_goal.HybridGoalCost`), under CEM (the V-JEPA 2-AC
    planner) and our MPPI. For the data-efficiency claim run it once per predictor
    (``--checkpoints DIR`` holding a predictor fine-tuned on a fraction of the data:
    ``--data.init_args.train_fraction``) and compare the reports."""
    return [
        SuiteTable(
            "Latent goal cost vs hybrid (paper: V-JEPA 2-AC vs + kinematic goal cost)",
            ("vjepa-cem", "vjepa-cem-hybrid", "vjepa-mppi", "vjepa-mppi-hybrid"),
            "reach",
        ),
    ]



@SUITES.register(
    "granular-hybrid",
    description="the DINO-WM-style model with and without the kinematic goal cost (Granular)",
)
def granular_hybrid() -> list[SuiteTable]:
    """The paper's hybrid DINO-WM experiment on Granular: the DINO-WM-style predictor
    (:mod:`tactic.models.dino_wm`) planned on its latent goal cost alone and with the
    end-effector goal cost added, under CEM (DINO-WM's planner) and our MPPI; the episodes'
    ``final_goal_dist`` is the final Chamfer distance to the target pile."""
    return [
        SuiteTable(
            "Latent goal cost vs hybrid (paper: DINO-WM vs + kinematic goal cost)",
            ("dino-cem", "dino-cem-hybrid", "dino-mppi", "dino-mppi-hybrid"),
            "granular",
        ),
    ]
