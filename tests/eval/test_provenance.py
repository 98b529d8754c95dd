"""What determines an episode is recorded with it, and differences are named."""

import hashlib

from tactic.checkpoints import resolve_checkpoint
from tactic.eval.provenance import (
    checkpoint_files,
    differences,
    episode_provenance,
    sha256_file,
    source_sha256,
)
from tactic.eval.suites import SUITES, SuiteTable, suite_report, suite_runs


def test_sha256_of_a_file_matches_hashlib(tmp_path):
    f = tmp_path / "x.bin"
    f.write_bytes(b"tactic" * 1000)
    assert sha256_file(f) == hashlib.sha256(b"tactic" * 1000).hexdigest()
    f.write_bytes(b"other bytes, another size")
    assert sha256_file(f) == hashlib.sha256(b"other bytes, another size").hexdigest()


def test_provenance_fields_and_differences():
    a = episode_provenance("maze", "tactic-k", 3, 30, {}, {"self_collision": "a" * 64})
    assert a["task"] == "maze" and a["seed"] == 3 and a["max_steps"] == 30
    assert a["source_sha256"] == source_sha256() and len(a["source_sha256"]) == 64
    assert differences(a, dict(a)) == []
    b = {**a, "max_steps": 40, "task": "maze-dynamic", "checkpoints": {"self_collision": "b" * 64}}
    diff = differences(a, b)
    assert "task maze -> maze-dynamic" in diff and "max_steps 30 -> 40" in diff
    assert any(d.startswith("checkpoint self_collision sha256 aaaaaaaaaaaa -> bbbbbbbbbbbb")
               for d in diff)  # fmt: skip
    assert differences(None, a) == ["recorded without provenance (an older tactic eval)"]


def test_checkpoint_files_of_kinematic_and_learned_controllers(tmp_path):
    shipped_coll = resolve_checkpoint(None, "self_collision_kinova3", required=False)
    kin = checkpoint_files(False, {}, "kinova3")
    assert set(kin) == ({"self_collision_kinova3"} if shipped_coll else set())
    own = tmp_path / "wm.ckpt"
    own.write_bytes(b"weights")
    learned = checkpoint_files(True, {"world_model": str(own)}, "kinova3")
    assert learned["world_model"] == own  # an explicit file stands for all world-model roles
    assert not {"world_model_notac", "world_model_notacnomask"} & set(learned)
    if resolve_checkpoint(None, "draft", required=False):
        assert "draft" in learned and "value" in learned


def test_suites_are_registered_and_report_each_table():
    assert "maze-ablations" in SUITES.names()
    tables = SUITES.make("maze-ablations")
    assert all(isinstance(t, SuiteTable) for t in tables) and len(tables) == 6
    runs = suite_runs("maze-ablations", base_task="maze")
    assert len(runs) == len(set(runs))  # tactic runs once on the base task
    assert ("tactic@maze-dynamic", "maze-dynamic", "tactic") in runs
    s = {"episodes": 1, "sr": 0.0, "sr_ci95": [0, 0], "ttc_mean": float("nan"),
         "ttc_std": float("nan"), "fv_mean": 0.0, "fv_std": 0.0, "jerk_mean": 1.0,
         "jerk_std": 0.0, "action_mag_mean": 1.0, "plan_ms_median": 2.0, "steps_per_s": 10.0,
         "wall_s": 60.0}  # fmt: skip
    report = suite_report("maze-ablations", {"tactic": s}, {"tactic-l": "no file"}, ["--x"])
    assert report.count("\n## ") == 7 and "- **tactic-l not run**: no file" in report
    assert "| tactic | 10.0 | 1.0 |" in report
