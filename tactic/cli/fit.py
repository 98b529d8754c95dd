"""``tactic fit``: LightningCLI over the model zoo.

Any ``LightningModule`` / ``LightningDataModule`` importable by class path can be trained:

    tactic fit --model tactic.models.WorldModel --data tactic.data.EpisodeDataModule ...
    tactic fit --config configs/world_model.yaml

The same ``main(args)`` serves the shell and the tests (``main(["fit", ...])``).
"""

from __future__ import annotations


def main(argv: list[str] | None = None, run: bool = True):
    from lightning.pytorch import LightningDataModule, LightningModule
    from lightning.pytorch.cli import LightningCLI

    argv = list(argv or [])
    # `tactic fit ...` means the LightningCLI subcommand `fit` unless another is named
    if not argv or argv[0] not in ("fit", "validate", "test", "predict"):
        argv = ["fit", *argv]
    cli = LightningCLI(
        LightningModule,
        LightningDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        args=argv,
        run=run,
        save_config_kwargs={"overwrite": True},
        auto_configure_optimizers=False,
    )
    return 0 if run else cli
