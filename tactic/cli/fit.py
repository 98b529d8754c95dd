"""``tactic fit``: LightningCLI over the model zoo.

Any ``LightningModule`` / ``LightningDataModule`` importable by class path can be trained:

    tactic fit --model tactic.models.WorldModel --data tactic.data.EpisodeDataModule ...
    tactic fit --config configs/maze/world_model_cpu.yaml

The same ``main(args)`` serves the shell and the tests (``main(["fit", ...])``).

Dataset statistics and shapes are linked from the instantiated DataModule into the model's
init arguments (never copied by hand into configs): ``data.stats`` gives ``action_mean``,
``action_std`` and ``qd_std``; ``data.image_size``, ``data.n_taxels``, ``data.context`` (L) and
``data.horizon`` (H) give the model arguments of the same names. A link is skipped when the
chosen model has no such argument or the DataModule no such attribute, so other models and
DataModules train through the same CLI.
"""

from __future__ import annotations

from typing import Any


def _stat(stats: Any, name: str, field: str) -> list[float] | None:
    """``stats[name][field]`` (or ``stats[f"{name}_{field}"]``) as a list of floats."""
    if stats is None:
        return None
    value = None
    if name in stats and isinstance(stats[name], dict):
        value = stats[name].get(field)
    elif f"{name}_{field}" in stats:
        value = stats[f"{name}_{field}"]
    if value is None:
        raise KeyError(
            f"DataModule stats have no {name!r} {field!r} (keys: {sorted(map(str, stats))})"
        )
    if hasattr(value, "tolist"):
        value = value.tolist()
    return [float(v) for v in value]


def action_mean(stats: Any) -> list[float] | None:
    return _stat(stats, "action", "mean")


def action_std(stats: Any) -> list[float] | None:
    return _stat(stats, "action", "std")


def qd_std(stats: Any) -> list[float] | None:
    return _stat(stats, "qd", "std")


def _cli_class():
    from lightning.pytorch.cli import LightningCLI

    class TacticCLI(LightningCLI):
        def add_arguments_to_parser(self, parser) -> None:
            for fn in (action_mean, action_std, qd_std):
                parser.link_arguments(
                    "data.stats", f"model.init_args.{fn.__name__}", compute_fn=fn,
                    apply_on="instantiate",
                )  # fmt: skip
            for name in ("image_size", "n_taxels", "context", "horizon", "latent_dim", "qd_max"):
                parser.link_arguments(
                    f"data.{name}", f"model.init_args.{name}", apply_on="instantiate"
                )

    return TacticCLI


def user_error(exc: BaseException) -> BaseException | None:
    """The dataset error behind ``exc``, if any: jsonargparse wraps the DataModule's own
    error in a "does not validate against any of the Union subtypes" report of many lines,
    chained (``__cause__`` / ``__context__``) to the original."""
    from tactic.data.storage import DatasetError

    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, DatasetError):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


def main(argv: list[str] | None = None, run: bool = True):
    """Run LightningCLI on ``argv`` (``fit`` unless another subcommand is named).

    Returns 0 (or, with ``run=False``, the parsed and instantiated CLI). A dataset that
    cannot be used (missing, incomplete, corrupt) is reported in one line on stderr, with
    exit status 2 (``SystemExit``), instead of jsonargparse's nested traceback.
    """
    import sys

    from lightning.pytorch import LightningDataModule, LightningModule

    argv = list(argv or [])
    # `tactic fit ...` means the LightningCLI subcommand `fit` unless another is named;
    # with run=False LightningCLI only parses and instantiates (no subcommand)
    if run and (not argv or argv[0] not in ("fit", "validate", "test", "predict")):
        argv = ["fit", *argv]
    try:
        cli = _cli_class()(
            LightningModule,
            LightningDataModule,
            subclass_mode_model=True,
            subclass_mode_data=True,
            args=argv,
            run=run,
            save_config_kwargs={"overwrite": True},
            auto_configure_optimizers=False,
        )
    except Exception as e:
        cause = user_error(e)
        if cause is None:
            raise
        print(f"tactic fit: error: {cause}", file=sys.stderr)
        raise SystemExit(2) from None
    return 0 if run else cli
