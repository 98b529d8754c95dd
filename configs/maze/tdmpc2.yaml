# TD-MPC2 (paper baseline B4), trained offline on every episode (expert + random play) with
# rewards relabelled from the task's success / progress definition (docs/baselines.md).
#   tactic fit --config configs/maze/tdmpc2.yaml --data.init_args.root data/maze
# The checkpoint (runs/tdmpc2/version_*/checkpoints/last.ckpt) is the `tdmpc2` controller's:
#   tactic eval --controller tdmpc2 --tdmpc2 <ckpt>
# Sizes (n_taxels, image_size, qd_max, qd_std, horizon) are linked from the DataModule.
seed_everything: 0
trainer:
  max_epochs: 100
  max_time: "00:00:08:00"     # the CPU budget of a run; the reference trains for 1-10 M steps
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: tdmpc2
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # often: a time-limited run keeps its latest weights
        save_last: true
        save_top_k: 1
        every_n_train_steps: 20  # optimizer steps: two per batch (model, policy)
        save_weights_only: true
model:
  class_path: tactic.baselines.tdmpc2.TDMPC2
  init_args:
    latent_dim: 128           # reference 1M preset: 128 (5M: 512)
    enc_dim: 256
    mlp_dim: 256              # reference 1M preset: 384; 256 keeps the CPU planner usable
    num_q: 5
    num_bins: 101
    discount: 0.99
    rho: 0.5
    lr: 0.0003
data:
  class_path: tactic.baselines.offline.SequenceDataModule
  init_args:
    root: data/maze_small     # a `tactic collect` output folder
    horizon: 3                # H, linked into the model
    batch_size: 64            # reference: 256 (CPU budget)
    val_fraction: 0.1
    stride: 1
    num_workers: 0
    seed: 0
