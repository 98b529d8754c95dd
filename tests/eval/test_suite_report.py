"""Suite reports: the paper's numbers beside ours and paired-by-seed differences."""

import pytest

from tactic.eval.metrics import paired_difference, summarize
from tactic.eval.suites import SUITES, suite_report, suite_runs
from tactic.planners.controller import CONTROLLERS


def _row(controller: str, seed: int, success: bool, fv: int) -> dict:
    return dict(controller=controller, task="maze", seed=seed, success=success, steps=100,
                ttc_s=2.5 if success else float("nan"), fv=fv, fv_all=2 * fv, jerk=1.0,
                jerk_after_1s=1.0, action_mag=0.5, max_force=10.0, final_goal_dist=0.1,
                plan_ms_median=5.0, wall_s=3.0)  # fmt: skip


def test_paired_difference_uses_common_seeds_only():
    a = [_row("a", s, True, fv=s) for s in range(5)]
    b = [_row("b", s, s % 2 == 0, fv=0) for s in (0, 1, 2, 3)]  # seed 4 not run by b
    m, lo, hi, n = paired_difference(a, b, "success")
    assert n == 4 and m == pytest.approx(0.5) and lo <= m <= hi
    assert paired_difference(a, b, "fv")[0] == pytest.approx(1.5)  # (0 + 1 + 2 + 3) / 4
    assert paired_difference(a, [], "fv")[3] == 0


def test_baseline_suites_name_registered_controllers_and_the_papers_numbers():
    for name in ("maze-baselines", "bed-bathing"):
        assert name in SUITES.names()
        for table in SUITES.make(name):
            assert set(table.controllers) <= set(CONTROLLERS.names())
            assert table.controllers[-1] == "tactic"  # the paired reference
            assert set(table.paper) <= set(table.controllers)
    runs = suite_runs("maze-baselines", base_task="maze")
    assert [r.label for r in runs] == ["tdmpc2", "dreamerv3", "tactic", "diffusion-policy"]
    bed = suite_runs("bed-bathing", base_task="bed-bathing")
    assert [r.label for r in bed] == ["tactic-l", "tactic-k", "tactic", "dreamerv3"]
    assert {r.task for r in bed} == {"bed-bathing"}
    assert suite_runs("bed-bathing", base_task="maze")[0].label == "tactic-l@bed-bathing"


def test_suite_report_prints_paper_table_and_paired_lines():
    rows = {
        "tactic": [_row("tactic", s, True, fv=1) for s in range(4)],
        "dreamerv3": [_row("dreamerv3", s, s == 0, fv=3) for s in range(4)],
    }
    summary = {k: summarize(v) for k, v in rows.items()}
    missing = {"tdmpc2": "no checkpoint"}
    report = suite_report("maze-baselines", summary, missing, ["--suite", "maze-baselines"],
                          rows=rows)  # fmt: skip
    assert "| dreamerv3 | 75.9 | - | 82.4 ± 28.7 | - |" in report  # the paper's row
    assert "| tdmpc2 | 65.1 | - | 93.9 ± 34.0 | - |" in report
    # dreamerv3 - tactic: SR (0, -1, -1, -1) -> -75 points; FV +2; FV-all +4
    line = next(ln for ln in report.splitlines() if ln.startswith("- dreamerv3:"))
    assert "SR -75.0 points" in line and "FV +2.0" in line and "FV-all +4.0" in line
    assert "over 4 seeds" in line
    assert "- **tdmpc2 not run**: no checkpoint" in report
    # without rows (older callers) the report still has every table, no paired lines
    plain = suite_report("maze-baselines", summary, missing, None)
    assert "Paired by seed" not in plain and plain.count("\n## ") == 3
