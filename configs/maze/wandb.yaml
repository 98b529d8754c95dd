# Optional overlay: log to Weights & Biases in offline mode (no network here) besides CSV.
#   tactic fit --config configs/maze/world_model_cpu.yaml --config configs/maze/wandb.yaml
# Sync later from a connected machine with `wandb sync runs/wandb/offline-run-*`.
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: world_model
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args:
        save_dir: runs
        project: tactic
        offline: true
