"""From a baseline's training run to a shipped checkpoint: slim copy and model card.

``scripts/train_baselines_v1.sh`` trains TD-MPC2, DreamerV3 and Diffusion Policy with
``tactic fit`` and calls :func:`slim_baseline` and :func:`write_card` on each run
(``scripts/baseline_card.py`` is the card's command line). Everything the card states is read
from the run (its ``config.yaml`` and ``metrics.csv``), the checkpoint and the dataset's own
index; nothing is typed in by hand.

Examples:
    >>> from tactic.baselines.release import BASELINES
    >>> BASELINES["tdmpc2"].controller, BASELINES["diffusion_policy"].role
    ('tdmpc2', 'diffusion_policy')
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch


@dataclass(frozen=True)
class Baseline:
    """One baseline: its checkpoint role, controller, model class and config."""

    role: str  # tactic.checkpoints.SHIPPED key
    controller: str  # tactic eval --controller
    title: str
    class_path: str  # the LightningModule, whose ``load`` is the controller's loading path
    config: str  # configs/<task>/ file (the Maze's)


BASELINES: dict[str, Baseline] = {
    "tdmpc2": Baseline("tdmpc2", "tdmpc2", "TD-MPC2 (paper B4)",
                       "tactic.baselines.tdmpc2.TDMPC2", "configs/maze/tdmpc2.yaml"),
    "dreamerv3": Baseline("dreamerv3", "dreamerv3", "DreamerV3 (paper B3)",
                          "tactic.baselines.dreamerv3.DreamerV3", "configs/maze/dreamerv3.yaml"),
    "diffusion_policy": Baseline(
        "diffusion_policy", "diffusion-policy", "Diffusion Policy",
        "tactic.baselines.diffusion_policy.modeling.DiffusionPolicy",
        "configs/maze/diffusion_policy.yaml",
    ),
}  # fmt: skip


def _import(class_path: str) -> Any:
    module, name = class_path.rsplit(".", 1)
    return getattr(importlib.import_module(module), name)


def baseline_of(checkpoint: dict) -> Baseline:
    """The :data:`BASELINES` entry of a loaded checkpoint dict (by its model class).

    Raises:
        ValueError: the checkpoint is not one of the three baselines'.
    """
    hp = checkpoint.get("hyper_parameters") or {}
    names = {hp.get("_class_path"), (checkpoint.get("tactic") or {}).get("model")}
    for b in BASELINES.values():
        if b.class_path in names or b.class_path.rsplit(".", 1)[1] in names:
            return b
    if "pred_horizon" in hp and "down_dims" in hp:  # a policy saved outside LightningCLI
        return BASELINES["diffusion_policy"]  # (DiffusionPolicy.load's own check)
    raise ValueError(f"not a baseline checkpoint (model {sorted(map(str, names - {None}))}; "
                     f"known: {[b.class_path for b in BASELINES.values()]})")  # fmt: skip


def load_baseline(path: str | Path) -> torch.nn.Module:
    """The model of a baseline checkpoint through its own ``load`` (the controllers' path)."""
    from tactic.models.world_model import read_checkpoint

    return _import(baseline_of(read_checkpoint(path)).class_path).load(path)


def slim_baseline(src: str | Path, dst: str | Path) -> Path:
    """Copy a baseline's training checkpoint without optimizer, loop or callback state.

    Diffusion Policy keeps its EMA weights only (its own ``slim_checkpoint``); TD-MPC2 and
    DreamerV3 keep the state dict (target / slow critics and return statistics included),
    the hyper-parameters and the ``tactic`` format entry. The result loads with the class's
    ``load`` and gives the same actions; it cannot resume training.
    """
    from tactic.models.world_model import read_checkpoint

    b = baseline_of(read_checkpoint(src))
    if b.role == "diffusion_policy":
        from tactic.baselines.diffusion_policy.modeling import slim_checkpoint
    else:
        from tactic.models.world_model import slim_checkpoint
    return slim_checkpoint(src, dst)


# ---------------------------------------------------------------------- the card's facts
def last_validation(metrics_csv: str | Path) -> dict[str, float] | None:
    """The ``val/*`` entries, epoch and step of the last row of a CSV log that has any
    (the held-out metrics of the last validation), or None when the run never validated."""
    with open(metrics_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    val = [r for r in rows if any(k.startswith("val/") and r[k] not in ("", None) for k in r)]
    if not val:
        return None
    last = val[-1]
    out = {k: float(v) for k, v in last.items() if k.startswith("val/") and v not in ("", None)}
    out["epoch"], out["step"] = float(last["epoch"]), float(last["step"])
    return out


def run_extent(metrics_csv: str | Path) -> dict[str, int]:
    """The last logged epoch and step of a run (its CSV log), train rows included."""
    with open(metrics_csv, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("step") not in ("", None)]
    if not rows:
        return {}
    return {"epoch": max(int(float(r["epoch"])) for r in rows if r.get("epoch")),
            "step": max(int(float(r["step"])) for r in rows)}  # fmt: skip


def dataset_split(data: dict) -> dict[str, Any]:
    """The episodes a DataModule configuration uses, per kind and split, from the dataset's
    index with the DataModule's own split functions (no episode is loaded).

    Args:
        data: the run's ``data`` section (``class_path``, ``init_args``).

    Returns:
        ``{"root", "task", "n_episodes", "kinds", "split": {kind: {"train": (episodes, rows),
        "val": (episodes, rows)}}, "val_fraction", "seed", "train_fraction"}``.
    """
    from tactic.data.datamodule import split_episodes, subset_episodes
    from tactic.data.storage import EpisodeStore

    args = data.get("init_args", {})
    cls = _import(data["class_path"])
    kinds = args.get("kinds") or getattr(cls, "DEFAULT_KINDS", None)
    root = Path(args["root"])
    store = EpisodeStore(root, kinds=tuple(kinds) if kinds else None)
    kinds_of = [e["kind"] for e in store.entries]
    vf, seed = float(args.get("val_fraction", 0.1)), int(args.get("seed", 0))
    tf = float(args.get("train_fraction", 1.0))
    train, val = split_episodes(kinds_of, vf, seed)
    train = subset_episodes(train, kinds_of, tf, seed)
    split: dict[str, dict[str, tuple[int, int]]] = {}
    for name, ids in (("train", train), ("val", val)):
        for i in ids:
            n, r = split.setdefault(kinds_of[i], {}).get(name, (0, 0))
            split[kinds_of[i]][name] = (n + 1, r + int(store.rows[i]))
    meta = json.loads((root / "metadata.json").read_text())
    return {"root": str(args["root"]), "task": meta.get("task"), "n_episodes": len(kinds_of),
            "kinds": sorted(set(kinds_of)), "split": split, "val_fraction": vf, "seed": seed,
            "train_fraction": tf}  # fmt: skip


def parameter_count(model: torch.nn.Module) -> tuple[int, int]:
    """(trained parameters, all parameters and buffers in the state dict) of a model."""
    trained = sum(p.numel() for p in model.parameters() if p.requires_grad)
    total = sum(t.numel() for t in model.state_dict().values())
    return trained, total


def _sha256(path: Path) -> str:
    h = hashlib.sha256()  # in blocks: the checkpoint may be large
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fmt(v: float) -> str:
    return "nan" if math.isnan(v) else f"{v:.4g}"


def _minutes(s: float) -> str:
    return f"{s / 60:.1f} min ({s:.0f} s)"


def model_card(
    run_dir: str | Path,
    ckpt: str | Path,
    command: str | None = None,
    wall_s: float | None = None,
    budget: str | None = None,
) -> str:
    """The markdown model card of a baseline checkpoint trained by the run in ``run_dir``.

    Args:
        run_dir: the run's log folder (``runs/<name>/version_<n>``: ``config.yaml``,
            ``metrics.csv``).
        ckpt: the (slim) checkpoint the card describes; loaded through the class's ``load``.
        command: the command that trained it (default: ``tactic fit --config
            <run_dir>/config.yaml``, which repeats the run's resolved configuration).
        wall_s: the measured wall time of the training command, s (default: from the run's
            files, ``config.yaml`` written at the start to ``metrics.csv`` last written).
        budget: the wall-clock budget the run was given, as stated by its launcher.

    Raises:
        FileNotFoundError: the run has no ``config.yaml`` or ``metrics.csv``.
    """
    import yaml

    run_dir, ckpt = Path(run_dir), Path(ckpt)
    config_path, metrics = run_dir / "config.yaml", run_dir / "metrics.csv"
    for p in (config_path, metrics):
        if not p.is_file():
            raise FileNotFoundError(f"{p} not found: is {run_dir} a `tactic fit` run folder?")
    config = yaml.safe_load(config_path.read_text())
    from tactic.models.world_model import read_checkpoint

    saved = read_checkpoint(ckpt)
    b = baseline_of(saved)
    model = _import(b.class_path).load(ckpt)
    trained, total = parameter_count(model)
    data = dataset_split(config["data"])
    trainer = config.get("trainer", {})
    extent = run_extent(metrics)
    val = last_validation(metrics)
    if wall_s is None:
        wall_s = metrics.stat().st_mtime - config_path.stat().st_mtime
    model_args = config["model"].get("init_args", {})
    hp = saved.get("hyper_parameters", {})
    digest = _sha256(ckpt)

    lines = [
        f"# {ckpt.parent.name}/{ckpt.name} — {b.title} baseline (`{b.controller}`), "
        f"trained on `{data['root']}` (task `{data['task']}`)",
        "",
        f"`{b.class_path}`, config `{b.config}` with the run's overrides (resolved: "
        f"`{config_path}`). {trained:,} trained parameters ({total:,} values in the state "
        f"dict, target copies, EMA and buffers included); slim checkpoint (weights, "
        f"hyper-parameters, no optimizer state) {ckpt.stat().st_size / 1e6:.1f} MB, sha256 "
        f"`{digest[:8]}…{digest[-4:]}`. Found by `tactic eval --controller "
        f"{b.controller}` for the tasks of checkpoint group `{ckpt.parent.name}`.",
        "",
        "Model arguments (from the config; sizes linked from the dataset are in the "
        "checkpoint's hyper-parameters):",
        "",
        "| argument | value |",
        "|---|---|",
    ]
    for k, v in model_args.items():
        if str(k).startswith("_"):
            continue
        if v is None and hp.get(k) is not None:  # filled from the data when training started
            v = hp[k] if not isinstance(hp[k], list | tuple) or len(hp[k]) <= 4 else "(data)"
            lines.append(f"| `{k}` (from the data) | `{v}` |")
        else:
            lines.append(f"| `{k}` | `{v}` |")
    for k in ("n_taxels", "image_size", "n_dof", "horizon"):
        if k in hp and k not in model_args:
            lines.append(f"| `{k}` (from the data) | `{hp[k]}` |")
    lines += ["", "## Data", ""]
    da = config["data"].get("init_args", {})
    lines.append(
        f"`{data['root']}` (task `{data['task']}`), `{config['data']['class_path']}`: "
        f"{data['n_episodes']} episodes of kinds {', '.join(data['kinds'])}; split by episode "
        f"per kind (val_fraction {data['val_fraction']}, seed {data['seed']}"
        + (f", train_fraction {data['train_fraction']}" if data["train_fraction"] != 1 else "")
        + f"), batch size {da.get('batch_size')}."
    )
    lines += ["", "| kind | train episodes | train rows | held-out episodes | held-out rows |",
              "|---|---|---|---|---|"]  # fmt: skip
    for kind, s in sorted(data["split"].items()):
        (tn, tr), (vn, vr) = s.get("train", (0, 0)), s.get("val", (0, 0))
        lines.append(f"| {kind} | {tn} | {tr:,} | {vn} | {vr:,} |")
    lines += ["", "## Training", "", "```bash", command or f"tactic fit --config {config_path}",
              "```", ""]  # fmt: skip
    limits = f"max_epochs {trainer.get('max_epochs')}, max_time {trainer.get('max_time')}"
    if trainer.get("max_steps") not in (None, -1):
        limits += f", max_steps {trainer['max_steps']}"
    per_batch = 2 if b.role == "tdmpc2" else 1  # TD-MPC2: a model and a policy step per batch
    step = int(saved.get("global_step") or 0)
    lines.append(
        f"The checkpoint holds the weights after {step // per_batch:,} training batches "
        f"(Lightning global step {step:,}"
        + (", two optimizer steps per batch" if per_batch == 2 else "")
        + f"; epoch counter {saved.get('epoch')}). The CSV log's last row: epoch "
        f"{extent.get('epoch')}, step {extent.get('step')}. Limits: {limits}"
        + (f"; budget {budget}" if budget else "")
        + f". Wall time of the training command: {_minutes(wall_s)}."
    )
    lines += ["", "## Held-out episodes (last validation)", ""]
    if val is None:
        lines.append("The run logged no validation (it stopped before its first one).")
    else:
        lines.append(f"Epoch {int(val.pop('epoch'))}, step {int(val.pop('step'))} "
                     f"(`{metrics}`):")  # fmt: skip
        lines += ["", "| metric | value |", "|---|---|"]
        lines += [f"| `{k}` | {_fmt(v)} |" for k, v in sorted(val.items())]
    lines += ["", "Closed-loop results: `docs/results.md` (`tactic eval --suite maze-baselines`)."]
    return "\n".join(lines) + "\n"


def write_card(run_dir: str | Path, ckpt: str | Path, out: str | Path, **kwargs: Any) -> Path:
    """Write :func:`model_card` to ``out``."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(model_card(run_dir, ckpt, **kwargs))
    return out
