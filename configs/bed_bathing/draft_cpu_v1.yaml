# Draft world model for Bed Bathing, distilled from checkpoints/bed-bathing/world_model_cpu.ckpt
# with the Maze's recipe (configs/maze/draft_cpu_v1.yaml) on data/bed_bathing
# (bash scripts/train_bed_bathing_v1.sh).
seed_everything: 0
trainer:
  max_epochs: 3
  accelerator: cpu
  devices: 1
  log_every_n_steps: 10
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: bed_bathing_draft_cpu_v1
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # the latest epoch, and last.ckpt
        save_top_k: 1
        save_last: true
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # the best epoch on held-out episodes
        monitor: val/loss
        filename: best-{epoch}-{step}
        save_top_k: 1
model:
  class_path: tactic.models.DraftWorldModel
  init_args:
    teacher: checkpoints/bed-bathing/world_model_cpu.ckpt
    hidden: 256               # width not given by the paper; 256 keeps N = 100 rollouts cheap
    gt_weight: 0.0            # paper: pure imitation of the full model
    lr: 0.001
data:
  class_path: tactic.data.datamodule.EpisodeDataModule
  init_args:
    root: data/bed_bathing
    context: 3                # L, linked into the model
    horizon: 8                # H, linked into the model
    batch_size: 32            # B
    val_fraction: 0.1         # held-out episodes of each kind
    stride: 16
    num_workers: 0
    seed: 0
