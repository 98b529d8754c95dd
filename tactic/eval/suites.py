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

from dataclasses import dataclass, field
from typing import NamedTuple

from tactic.registry import Registry


@dataclass(frozen=True)
class SuiteTable:
    """One table of a suite: a title and the controllers it compares on one task.

    ``task`` None means the run's ``--task``; ``"{base}"`` in it is replaced by that task
    (``"{base}-dynamic"``: the dynamic variant of whichever Maze the run uses).

    ``paper`` holds the numbers the paper reports for this table, per controller (keys
    ``sr``, ``ttc``, ``fv``, ``jerk``; strings as printed there), ``paper_note`` where they
    come from. The report pairs every controller by seed against the table's last one (the
    method, by convention).
    """

    title: str
    controllers: tuple[str, ...]
    task: str | None = None
    paper: dict[str, dict[str, str]] = field(default_factory=dict)
    paper_note: str = ""


class Run(NamedTuple):
    """One row of a run: its label in the tables and files, its task and controller."""

    label: str
    task: str
    controller: str


SUITES: Registry[list[SuiteTable]] = Registry("suite")


# the paper's Maze row of TACTIC, shared by its simulation tables
_TACTIC_MAZE = dict(sr="87.2", ttc="22.4 ± 8.1", fv="39.0 ± 55.9")


@SUITES.register("maze-ablations", description="the paper's simulation study: six ablation tables")
def maze_ablations() -> list[SuiteTable]:
    """The paper's simulation tables (3D Maze) and the dynamic Maze."""
    return [
        SuiteTable(
            "Contact-centric representation (paper: NoTacNoMask / NoTac / TACTIC)",
            ("tactic-notacnomask", "tactic-notac", "tactic"),
            paper={
                "tactic-notacnomask": dict(sr="63.5", ttc="20.3 ± 4.7", fv="84.4 ± 53.9"),
                "tactic-notac": dict(sr="72.1", ttc="23.8 ± 8.5", fv="55.1 ± 56.7"),
                "tactic": _TACTIC_MAZE,
            },
            paper_note="paper Tab. modality ablation",
        ),
        SuiteTable(
            "Contact-aware sampling (paper: NoCaSa / TACTIC)",
            ("tactic-nocasa", "tactic"),
            paper={
                "tactic-nocasa": dict(fv="111.9 ± 71.2", jerk="5.87 ± 2.98"),
                "tactic": dict(fv="39.0 ± 55.9", jerk="2.83 ± 3.23"),
            },
            paper_note="paper Tab. contact-aware results",
        ),
        SuiteTable(
            "Latent / kinematic / hybrid rollouts (paper: TACTIC-L / TACTIC-K / TACTIC)",
            ("tactic-l", "tactic-k", "tactic"),
            paper={
                "tactic-l": dict(sr="64.1", ttc="47.9 ± 13.4", fv="108.3 ± 41.4"),
                "tactic-k": dict(sr="43.6", ttc="71.8 ± 4.3", fv="79.9 ± 38.2"),
                "tactic": _TACTIC_MAZE,
            },
            paper_note="paper Tab. hybrid",
        ),
        SuiteTable(
            "Safety QP (paper: contact-aware vs contact-aware + QP)",
            ("tactic-noqp", "tactic"),
            paper={"tactic-noqp": dict(fv="84.3 ± 39.8"), "tactic": dict(fv="50.0 ± 20.1")},
            paper_note="paper appendix Tab. QP ablation; its FV is from multi-contact trials",
        ),
        SuiteTable(
            "Terminal value (paper: without / with the value function)",
            ("tactic-novalue", "tactic"),
            paper={"tactic-novalue": dict(sr="20.0"), "tactic": dict(sr="60.0")},
            paper_note="paper appendix: SR over 10 trials (2/10 and 6/10)",
        ),
        SuiteTable(
            "Dynamic Maze (moving poles): TACTIC-K / TACTIC",
            ("tactic-k", "tactic"),
            "{base}-dynamic",
            paper_note="the paper reports no simulated table for the dynamic Maze",
        ),
    ]


@SUITES.register(
    "maze-baselines", description="the paper's model-based baselines and Diffusion Policy vs TACTIC"
)
def maze_baselines() -> list[SuiteTable]:
    """The paper's comparison with alternate model-based methods (offline TD-MPC2 and
    DreamerV3, Tab. sim_baselines) and the imitation baseline (Diffusion Policy, which the
    paper compares on hardware only), on the Maze."""
    return [
        SuiteTable(
            "Model-based baselines (paper: TD-MPC2 / DreamerV3 / TACTIC)",
            ("tdmpc2", "dreamerv3", "tactic"),
            paper={
                "tdmpc2": dict(sr="65.1", fv="93.9 ± 34.0"),
                "dreamerv3": dict(sr="75.9", fv="82.4 ± 28.7"),
                "tactic": dict(sr="87.2", fv="39.0 ± 55.9"),
            },
            paper_note="paper Tab. sim_baselines, Maze columns",
        ),
        SuiteTable(
            "Imitation baseline (paper: Diffusion Policy / TACTIC, real Maze)",
            ("diffusion-policy", "tactic"),
            paper={
                "diffusion-policy": dict(sr="40 (2/5)", ttc="300 ± 45.2", fv="0.0 ± 0.0"),
                "tactic": dict(sr="60 (3/5)", ttc="71.4 ± 10.4", fv="70.3 ± 29.4"),
            },
            paper_note="paper Tab. real_results, hardware Maze over 5 trials (no simulated DP "
            "table in the paper)",
        ),
    ]


@SUITES.register(
    "bed-bathing", description="Bed Bathing: hybrid vs its parts, and offline DreamerV3 vs TACTIC"
)
def bed_bathing() -> list[SuiteTable]:
    """The paper's second simulated task: TACTIC against its kinematic-only and latent-only
    variants, and the Bed Bathing columns of its comparison with alternate model-based
    methods (DreamerV3; the paper reports no TD-MPC2 there). The report adds the person's
    table (wipe coverage, forces on the person) to each."""
    return [
        SuiteTable(
            "Latent / kinematic / hybrid rollouts on Bed Bathing",
            ("tactic-l", "tactic-k", "tactic"),
            "bed-bathing",
            paper={"tactic": dict(sr="79.5", fv="22.6 ± 45.2")},
            paper_note="paper Tab. sim_baselines; the paper ablates on the Maze only",
        ),
        SuiteTable(
            "Model-based baseline on Bed Bathing (paper: DreamerV3 / TACTIC)",
            ("dreamerv3", "tactic"),
            "bed-bathing",
            paper={
                "dreamerv3": dict(sr="51.6", fv="63.8 ± 17.4"),
                "tactic": dict(sr="79.5", fv="22.6 ± 45.2"),
            },
            paper_note="paper Tab. sim_baselines, Bed Bathing columns",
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
    rows: dict[str, list[dict]] | None = None,
) -> str:
    """``report.md`` of a suite run: per paper table ours, the paper's numbers beside them
    and, given the episode ``rows``, every controller paired by seed against the table's
    last one; then the cost of the run.

    Args:
        suite: registered suite name.
        summary: label -> :func:`tactic.eval.metrics.summarize` of its episodes.
        missing: label -> why it did not run (a checkpoint not found).
        argv: the command's arguments (quoted in the report).
        base_task: the run's ``--task``.
        rows: label -> its episode records (for the paired differences).
    """
    from tactic.eval.metrics import paired_line
    from tactic.eval.report import link_share_table, markdown_table, person_table

    lines = [f"# {suite}", "", "Command: `tactic eval " + " ".join(argv or []) + "`", ""]
    for table in SUITES.make(suite):
        lines += [f"## {table.title}", ""]
        task = table_task(table, base_task)
        labels = [run_label(c, task, base_task) for c in table.controllers]
        have = {n: summary[n] for n in labels if n in summary}
        if have:
            lines += [markdown_table(have), ""]
            person = person_table(have)  # a task with a person: the wipe, the forces on them
            if person:
                lines += [person, ""]
            shares = link_share_table(have)
            if shares:
                lines += [
                    "Where the contact force went: % of the arm's contact impulse per link "
                    "(in parentheses, % of that link's force a pad sensed).",
                    "",
                    shares,
                    "",
                ]
        if table.paper:
            lines += [
                f"The paper ({table.paper_note}):" if table.paper_note else "The paper:",
                "",
                paper_table(table),
                "",
            ]
        elif table.paper_note:
            lines += [f"The paper: {table.paper_note}.", ""]
        ref = labels[-1]
        pairs = [n for n in labels[:-1] if rows and n in rows and ref in rows]
        if pairs:
            lines += [f"Paired by seed against `{ref}` (row minus {ref}, 95% bootstrap):", ""]
            lines += [paired_line(n, rows[n], rows[ref]) for n in pairs] + [""]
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


def paper_table(table: SuiteTable) -> str:
    """The paper's numbers of one suite table as markdown (``-``: not reported).

    Examples:
        >>> t = SuiteTable("x", ("a", "b"), paper={"a": {"sr": "50"}, "b": {"fv": "1 ± 2"}})
        >>> print(paper_table(t).splitlines()[-1])
        | b | - | - | 1 ± 2 | - |
    """
    lines = ["| controller | SR (%) | TTC (s) | FV (steps) | jerk |", "|---|---|---|---|---|"]
    for name in table.controllers:
        p = table.paper.get(name, {})
        cells = " | ".join(p.get(k, "-") for k in ("sr", "ttc", "fv", "jerk"))
        lines.append(f"| {name} | {cells} |")
    return "\n".join(lines)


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
