"""Untrained baseline checkpoints for latency benchmarks (``tactic bench controller --untrained``).

A controller's latency depends on its architecture and planning budget, not on what its
weights learned. The TD-MPC2 and DreamerV3 checkpoints are not shipped (they are trained by
the user, docs/baselines.md), so to time those controllers :func:`untrained_checkpoint`
builds the model of the shipped ``configs/maze/<role>.yaml`` (its ``model`` section, with the
sizes ``tactic fit`` links from the DataModule taken from the task and the environment
instead) at its seeded initialisation and saves it as an ordinary checkpoint; the controller
then loads that file through its usual path (:func:`tactic.baselines.offline.load_for_task`).
Its actions are meaningless: only the timings are.

Examples:
    >>> from tactic.bench.untrained import UNTRAINED
    >>> sorted(UNTRAINED)
    ['dreamerv3', 'tdmpc2', 'tdmpc2-cpu']
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
import yaml

if TYPE_CHECKING:
    from tactic.envs.task import TaskSpec

# the source checkout's configs (absent after a non-editable install: pass config=)
SOURCE_CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@dataclass(frozen=True)
class UntrainedSpec:
    """How a controller's model is built untrained.

    Attributes:
        keyword: the ``make_controller`` keyword of its checkpoint (also the CLI option,
            ``--<keyword>``, and the checkpoint role).
        config: the ``tactic fit`` config whose ``model`` section is built, relative to
            ``configs/``.
    """

    keyword: str
    config: str


# controllers whose checkpoints are not shipped -> what builds them untrained
UNTRAINED = {
    "tdmpc2": UntrainedSpec("tdmpc2", "maze/tdmpc2.yaml"),
    "tdmpc2-cpu": UntrainedSpec("tdmpc2", "maze/tdmpc2.yaml"),
    "dreamerv3": UntrainedSpec("dreamerv3", "maze/dreamerv3.yaml"),
}


def _read_config(path: Path) -> tuple[type, dict, dict]:
    """(model class, model.init_args, data.init_args) of a ``tactic fit`` config."""
    cfg = yaml.safe_load(path.read_text())
    try:
        class_path = cfg["model"]["class_path"]
        init = dict(cfg["model"].get("init_args") or {})
    except (KeyError, TypeError):
        raise ValueError(f"{path} has no model.class_path: not a tactic fit config") from None
    data = dict(((cfg.get("data") or {}).get("init_args")) or {})
    module, _, name = class_path.rpartition(".")
    return getattr(importlib.import_module(module), name), init, data


def untrained_checkpoint(
    controller: str,
    task: TaskSpec,
    image_size: tuple[int, int] | None,
    path: str | Path,
    seed: int = 0,
    config: str | Path | None = None,
    **overrides: Any,
) -> dict:
    """Save the untrained model of ``controller`` for ``task`` to ``path``.

    The model is the config's ``model.init_args`` with the linked sizes filled in as
    ``tactic fit`` would from a dataset of ``task``: ``n_taxels`` and ``qd_max`` (rad/s) of
    the task's robot, ``image_size`` of the environment, ``horizon`` of the config's data
    section; ``qd_std`` stays unset (unit scale: it changes no size). Parameters are drawn
    under ``torch.manual_seed(seed)`` (the configs' ``seed_everything``) without touching
    the caller's random state. The file is written as ``tactic fit`` writes one (a
    Lightning checkpoint with the model's name and format).

    Args:
        controller: a key of :data:`UNTRAINED`.
        task: the environment's task (robot sizes).
        image_size: (H, W) px of the environment's images; None: a model without images.
        path: the checkpoint file to write.
        seed: initialisation seed.
        config: another ``tactic fit`` config (default: the controller's shipped one).
        **overrides: model arguments replacing the config's (tests build tiny models).

    Returns:
        ``{keyword: str(path)}``, the ``make_controller`` keyword that loads it, and
        ``"info"``: what was built (config, class, parameter count).

    Raises:
        KeyError: ``controller`` has no untrained build (the message lists those that do).
        FileNotFoundError: the config is absent (installed package: pass ``config=``).
    """
    import lightning.pytorch as pl

    from tactic.robots import load_robot

    if controller not in UNTRAINED:
        raise KeyError(
            f"no untrained build for controller {controller!r}; known: {sorted(UNTRAINED)} "
            "(the others ship their checkpoints or need none)"
        )
    spec = UNTRAINED[controller]
    cfg_path = Path(config).expanduser() if config is not None else SOURCE_CONFIGS / spec.config
    if not cfg_path.is_file():
        raise FileNotFoundError(
            f"config {cfg_path} not found; the configs/ folder ships with a source checkout, "
            "not with an installed package: pass config= the path of a copy"
        )
    cls, init, data = _read_config(cfg_path)
    robot = load_robot(task.robot, skin=task.skin)
    linked = {
        "n_taxels": task.n_taxels,
        "image_size": tuple(image_size) if image_size is not None else None,
        "qd_max": [float(v) for v in robot.qd_max],
    }
    if "horizon" in data:
        linked["horizon"] = int(data["horizon"])
    args = {**init, **linked, **overrides}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = cls(**args)
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, max_epochs=0, accelerator="cpu",
                         devices=1)  # fmt: skip
    trainer.strategy.connect(model)
    path = Path(path)
    trainer.save_checkpoint(path, weights_only=True)
    info = {
        "config": str(cfg_path),
        "model": f"{cls.__module__}.{cls.__name__}",
        "parameters": sum(p.numel() for p in model.parameters()),
        "init_seed": seed,
    }
    if overrides:
        info["overrides"] = {k: v for k, v in overrides.items()}
    return {spec.keyword: str(path), "info": info}
