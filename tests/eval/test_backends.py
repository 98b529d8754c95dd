"""``--backend ray``: the options, and a Ray run equal to a serial and a ``--workers 2`` run.

The equality tests start a local 2-CPU Ray instance in this process (``ray.init``), which
``tactic eval`` / ``tactic collect`` then use; they are slow (Ray's start and its workers'
imports of torch and MuJoCo) and skip when Ray cannot run here.
"""

import csv
import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from tactic.cli import main
from tactic.ray_pool import RayConfig

# wall-clock fields: the only ones allowed to differ between runs of the same seeds
CLOCK = ("wall_s", "plan_ms_median")


@pytest.fixture(scope="module")
def ray_2cpu():
    from tactic.ray_pool import import_ray

    try:
        ray = import_ray()
    except ImportError as e:
        pytest.skip(str(e))
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--ray-cpus", "2"], "--ray-cpus given without --backend ray"),
        (["--ray-address", "auto", "--ray-gpus", "1"], "--ray-address, --ray-gpus given"),
        (["--backend", "ray", "--ray-address", "auto", "--workers", "2"],
         "with --ray-address the cluster's resources decide"),  # fmt: skip
    ],
)
def test_ray_options_are_checked(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["eval", "--controller", "joint-p", "--out", str(tmp_path / "x"), *argv])
    assert e.value.code == 2 and message in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["collect", "--preset", "ci", "--out", str(tmp_path / "d"), *argv])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_ray_config():
    c = RayConfig(cpus=2.5, gpus=0.5)
    assert c.task_options() == {"num_cpus": 2.5, "num_gpus": 0.5, "max_retries": 0}
    assert c.threads == 2 and RayConfig(cpus=0.5).threads == 1
    with pytest.raises(ValueError, match="--ray-cpus must be > 0"):
        RayConfig(cpus=0)
    with pytest.raises(ValueError, match="needs >= 1 CPU"):
        RayConfig(local_cpus=0)


def _rows(out: Path) -> list[dict]:
    with open(out / "episodes.csv") as f:
        return [{k: v for k, v in r.items() if k not in CLOCK} for r in csv.DictReader(f)]


@pytest.mark.slow
def test_eval_ray_equals_serial_and_workers(ray_2cpu, tmp_path):
    """joint-p and tactic-k, 2 seeds of 25 steps: identical rows, records and traces."""
    common = ["eval", "--controller", "joint-p", "tactic-k", "--episodes", "2", "--seed", "3",
              "--max-steps", "25", "--threads", "1"]  # fmt: skip
    runs = {"serial": [], "workers": ["--workers", "2"], "ray": ["--backend", "ray"]}
    for name, extra in runs.items():
        assert main([*common, "--out", str(tmp_path / name), *extra]) == 0
    ref = _rows(tmp_path / "serial")
    assert len(ref) == 4 and {r["controller"] for r in ref} == {"joint-p", "tactic-k"}
    for name in ("workers", "ray"):
        assert _rows(tmp_path / name) == ref, name
        for label in ("joint-p", "tactic-k"):
            for seed in (3, 4):
                a, b = (tmp_path / n / "episodes" / label for n in ("serial", name))
                ra, rb = (json.loads((d / f"{seed}.json").read_text()) for d in (a, b))
                assert {k: v for k, v in ra.items() if k not in CLOCK} == {
                    k: v for k, v in rb.items() if k not in CLOCK
                }
                ta, tb = (np.load(d / f"{seed}.npz") for d in (a, b))
                assert sorted(ta.files) == sorted(tb.files)
                for k in ta.files:
                    np.testing.assert_array_equal(ta[k], tb[k], err_msg=f"{name} {label} {k}")
    # the Ray run is resumable like a local one: nothing left to run
    assert main([*common, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    assert _rows(tmp_path / "ray") == ref


def _episode_files(root: Path) -> dict[str, str]:
    """sha256 of every file of every episode; episode.json without the planner's wall time."""
    out = {}
    for p in sorted((root / "episodes").rglob("*")):
        if not p.is_file():
            continue
        rel = str(p.relative_to(root))
        if p.name == "episode.json":
            info = json.loads(p.read_text())
            del info["plan"]["seconds"]  # wall-clock time of the RRT: differs between runs
            out[rel] = json.dumps(info, sort_keys=True)
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.mark.slow
def test_collect_ray_equals_serial_and_workers(ray_2cpu, tmp_path):
    """The ci preset cut to 1 + 2 short episodes: the same episode files three ways."""
    from tactic.data.collect import collect
    from tactic.data.presets import preset
    from tactic.ray_pool import RayConfig

    cfg = preset("ci", n_expert=1, n_random=2, random_seconds=0.5, expert_seconds=8.0)
    cfg = dataclasses.replace(cfg, image_size=32)
    reports = {
        "serial": collect(tmp_path / "serial", cfg, workers=1, progress=False),
        "workers": collect(tmp_path / "workers", cfg, workers=2, progress=False),
        "ray": collect(tmp_path / "ray", cfg, progress=False, ray=RayConfig()),
    }
    for r in reports.values():
        assert r["collected"] == 3 and not r["failed"]
    ref = _episode_files(tmp_path / "serial")
    assert len([k for k in ref if k.endswith("episode.json")]) == 3
    for name in ("workers", "ray"):
        assert _episode_files(tmp_path / name) == ref, name
        idx = json.loads((tmp_path / name / "index.json").read_text())["episodes"]
        assert [e["name"] for e in idx] == ["expert_00000", "random_00000", "random_00001"]
