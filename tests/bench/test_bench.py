"""The one bench package: its timer, and each benchmark at tiny sizes."""

import json
import shutil
from pathlib import Path

import pytest

from tactic.bench.timing import device_sync, median_ms


def test_median_ms_hooks_run_untimed_around_each_call():
    calls: list[str] = []
    samples: list[float] = []
    r = median_ms(
        lambda: calls.append("fn") or len(calls),
        repeats=3,
        warmup=1,
        setup=lambda: calls.append("setup"),
        after=lambda res: calls.append(f"after {res}"),
        samples=samples,
    )
    assert calls[:3] == ["setup", "fn", "after 2"] and len(calls) == 12
    assert len(samples) == 3 and r["median_ms"] == sorted(samples)[1]
    assert device_sync("cpu") is None


def test_one_timer_across_the_package():
    """No benchmark module keeps a timer of its own (the budget deadline aside)."""
    import tactic.bench

    root = Path(tactic.bench.__file__).parent
    for p in root.glob("*.py"):
        n = p.read_text().count("perf_counter()")
        allowed = {"timing.py": 4, "planner.py": 2}.get(p.name, 0)  # planner: a deadline
        assert n == allowed, (p.name, n)


def test_planner_latency_at_a_tiny_size():
    from tactic.bench.planner import bench_latency

    rows = bench_latency(sizes=((8, 3),), repeats=3)
    assert [r["active_contacts"] for r in rows] == [0, 2]
    assert all(r["steps"] == 3 and r["total_median_ms"] > 0 for r in rows)
    assert all(r["sample_median_ms"] > 0 and r["rollout_median_ms"] > 0 for r in rows)


def test_controller_breakdown_of_a_kinematic_controller():
    from tactic.bench.planner import bench_controller

    r = bench_controller("tactic-k", steps=3)
    assert r["controller"] == "tactic-k" and r["steps"] == 3
    assert r["control_step_median_ms"] >= r["planner_median_ms"] > 0


def test_env_step_without_and_with_images():
    from tactic.bench.env import bench_env

    r = bench_env(steps=3, image_size=16)
    assert r["control_hz"] == 40 and r["image_size"] == 16
    assert r["no_images"]["step_median_ms"] > 0 and r["images"]["render_median_ms"] > 0
    assert r["proximity_mask_synthetic"]["mask_ms"] > 0


def test_proximity_bench_scene():
    from tactic.bench import proximity

    s = proximity.synthetic_scene(32, 32)
    assert s["depth"].shape == (32, 32) and s["taxel_points"].shape == (22, 3)
    r = proximity.bench_proximity(16, 16, repeats=1)
    assert r["mask_ms"] > 0 and r["visual_ms"] > 0 and r["taxel_ms"] > 0


def test_world_model_config_is_a_path_or_a_source_checkout_name(tmp_path):
    from tactic.bench.world_model import SOURCE_CONFIGS, config_model_args

    assert config_model_args()["backbone"] == "vit"
    copy = tmp_path / "mine.yaml"
    shutil.copy(SOURCE_CONFIGS / "world_model_cpu.yaml", copy)
    assert config_model_args(copy) == config_model_args("world_model_cpu.yaml")
    with pytest.raises(FileNotFoundError, match="pass the path of a config file"):
        config_model_args(tmp_path / "absent.yaml")
    with pytest.raises(FileNotFoundError, match="not found"):
        config_model_args("no_such_config.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("trainer: {}\n")
    with pytest.raises(ValueError, match="no model.init_args"):
        config_model_args(bad)


def test_loader_throughput_on_a_synthetic_dataset():
    from tactic.bench.data import bench_loader

    r = bench_loader(None, batch_size=4, batches=2, images=False, image_size=16)
    assert r["windows"] == 8 and r["windows_per_s"] > 0 and r["root"] == "synthetic"


def test_bench_cli_controller_takes_the_checkpoint_options(capsys, tmp_path):
    from tactic.cli import main

    with pytest.raises(SystemExit) as e:
        main(["bench", "controller", "--controller", "tactic", "--draft", str(tmp_path / "x")])
    assert e.value.code == 2 and "--draft checkpoint" in capsys.readouterr().err
    assert main(["bench", "controller", "--controller", "tactic-k", "--steps", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["benchmark"] == "controller"
    assert res["results"]["run"]["controller"] == "tactic-k"


def test_timed_adds_up_and_names_a_profiler_range_only_when_profiling():
    import torch
    from torch.profiler import profile

    from tactic.bench.timing import timed

    stats = {}
    for _ in range(2):
        with timed(stats, "block"):
            torch.ones(4).sum()
    assert set(stats) == {"block_ms"} and stats["block_ms"] > 0
    with profile() as prof:
        with timed(stats, "inside"):
            torch.ones(4).sum()
    assert any(e.name == "inside" for e in prof.events())
