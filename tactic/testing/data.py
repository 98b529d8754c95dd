"""Synthetic datasets in the stored format, written without a simulator (tests, benchmarks).

Values are random but typed and shaped like a real Maze dataset, so storage, validation,
statistics and the DataModule can be exercised in milliseconds. Joint and taxel counts come
from the robot (the package's default robot unless one is given).

Examples:
    >>> td = synthetic_episode(5, image_size=None)
    >>> td.batch_size, td.get(keys.Q).shape[-1], td.get(keys.TACTILE).shape[-1]
    (torch.Size([5]), 7, 22)
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from tactic import keys
from tactic.data.collect import progress_variables
from tactic.data.schema import PROGRESS
from tactic.data.stats import write_stats
from tactic.data.storage import (
    FORMAT_VERSION,
    META_FILE,
    episode_name,
    row_spec,
    write_episode,
    write_index,
    write_json_atomic,
)
from tactic.robots import Robot, load_robot


def synthetic_episode(
    rows: int, image_size: int | None = 16, seed: int = 0, robot: Robot | None = None
) -> TensorDict:
    """A (rows,) episode TensorDict with every stored key (images when ``image_size``).

    Args:
        rows: rows of the episode.
        image_size: px, square images; None for none.
        seed: value stream.
        robot: gives ``n_dof`` and ``n_taxels`` (default: ``load_robot()``).
    """
    robot = robot or load_robot()
    g = torch.Generator().manual_seed(seed)
    n, ns = robot.n_dof, robot.n_taxels
    f32 = torch.float32

    def r(*shape):
        return torch.randn(rows, *shape, generator=g, dtype=f32)

    def const(d):
        return torch.randn(1, d, generator=g, dtype=f32).expand(rows, d).clone()

    quat = torch.nn.functional.normalize(r(4), dim=-1)
    flag = torch.zeros(rows, 1, dtype=torch.bool)
    done = flag.clone()
    done[-1] = True
    td = TensorDict(
        {
            keys.TACTILE: (3 * r(ns)).clamp_min(0),
            keys.Q: r(n),
            keys.QD: r(n),
            keys.EE_POS: r(3),
            keys.EE_QUAT: quat,
            keys.GOAL_POS: const(3),
            keys.GOAL_QUAT: quat[:1].expand(rows, 4).clone(),
            keys.GOAL_Q: const(n),
            keys.ACTION: torch.cat([r(n)[:-1], torch.zeros(1, n)]),
            keys.SUCCESS: flag.clone(),
            keys.FORCE_VIOLATION: flag.clone(),
            keys.ACTION_CLIPPED: flag.clone(),
            keys.GOAL_DIST: r(1).abs(),
            keys.UNSENSED_FORCE: r(1).abs(),
            keys.DONE: done,
            keys.TERMINATED: flag.clone(),
            keys.TRUNCATED: done.clone(),
        },
        batch_size=[rows],
    )
    td.set(PROGRESS, torch.as_tensor(progress_variables(td)))
    if image_size:
        S = image_size
        td.set(keys.RGB, torch.randint(0, 256, (rows, S, S, 3), generator=g, dtype=torch.uint8))
        td.set(keys.DEPTH, torch.rand(rows, S, S, generator=g) + 1.0)
        td.set(keys.SEGMENTATION, torch.randint(0, 3, (rows, S, S), generator=g).to(torch.uint8))
        td.set(keys.PROXIMITY, torch.rand(rows, S, S, generator=g))
    return td


def make_synthetic_dataset(
    root: str | Path,
    rows: list[int] | tuple[int, ...] = (20, 15, 30, 12),
    kinds: list[str] | None = None,
    image_size: int | None = 16,
    stats: bool = True,
    robot: Robot | None = None,
) -> Path:
    """Write a dataset of synthetic episodes (kinds alternate expert / random by default).

    Args:
        root: dataset directory (created).
        rows: rows per episode.
        kinds: kind per episode.
        image_size: px, square images; None for a dataset without images.
        stats: also write ``stats.json``.
        robot: gives the sizes and the metadata's robot (default: ``load_robot()``).
    """
    robot = robot or load_robot()
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    kinds = kinds or ["expert" if i % 2 == 0 else "random" for i in range(len(rows))]
    counts: dict[str, int] = {}
    infos = {}
    first = None
    for i, (n, kind) in enumerate(zip(rows, kinds, strict=True)):
        td = synthetic_episode(n, image_size, seed=i, robot=robot)
        first = first if first is not None else td
        idx = counts.get(kind, 0)
        counts[kind] = idx + 1
        name = episode_name(kind, idx)
        info = {
            "kind": kind,
            "index": idx,
            "seed": i,
            "attempt": 0,
            "driver": "synthetic",
            "success": kind == "expert",
            "attempts": [{"attempt": 0, "planned": True}],
        }
        write_episode(root, name, td, info)
        infos[name] = {**info, "name": name, "rows": n}
    meta = {
        "format_version": FORMAT_VERSION,
        "task": "synthetic",
        "robot": {"name": robot.name, "n_dof": robot.n_dof, "n_taxels": robot.n_taxels},
        "taxel_layout": {"sha256": "0" * 64},
        "control": {"dt_s": 0.025, "rate_hz": 40.0, "f_safe_N": 15.0},
        "image_size": [image_size, image_size] if image_size else None,
        "images": bool(image_size),
        "row_keys": row_spec(first),
        "seed": 0,
        "versions": {"tactic": "synthetic"},
    }
    write_json_atomic(root / META_FILE, meta)
    write_index(root, infos)
    if stats:
        write_stats(root)
    return root
