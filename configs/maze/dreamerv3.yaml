# DreamerV3 (paper baseline B3), trained offline on every episode (expert + random play) with
# rewards relabelled from the task's success / progress definition (docs/baselines.md): the
# world model on the stored sequences, the actor-critic in imagination from their posteriors.
#   tactic fit --config configs/maze/dreamerv3.yaml --data.init_args.root data/maze
# The checkpoint (runs/dreamerv3/version_*/checkpoints/last.ckpt) is the `dreamerv3` controller's:
#   tactic eval --controller dreamerv3 --dreamerv3 <ckpt>
# Sizes (n_taxels, image_size, qd_max, qd_std, horizon) are linked from the DataModule.
seed_everything: 0
trainer:
  max_epochs: 100
  max_time: "00:00:08:00"     # the CPU budget of a run; the reference trains for ~1 M updates
  accelerator: cpu
  devices: 1
  log_every_n_steps: 5
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: dreamerv3
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # often: a time-limited run keeps its latest weights
        save_last: true
        save_top_k: 1
        every_n_train_steps: 10
        save_weights_only: true
model:
  class_path: tactic.baselines.dreamerv3.DreamerV3
  init_args:
    deter: 512                # reference size1m preset: deter 512, hidden 64, classes 4
    hidden: 64
    stoch: 32
    classes: 4
    units: 64                 # size1m: units 64, depth 4
    layers: 3
    dec_depth: 4
    imag_horizon: 15
    lr: 0.0003                # reference 4e-5 over ~1 M updates; a CPU run makes ~100
    warmup_steps: 10          # reference 1000
data:
  class_path: tactic.baselines.offline.SequenceDataModule
  init_args:
    root: data/maze_small     # a `tactic collect` output folder
    horizon: 16               # H RSSM steps (H + 1 rows), linked into the model; reference 64
    batch_size: 16            # reference: 16
    val_fraction: 0.1
    stride: 8
    val_stride: 16
    num_workers: 0
    seed: 0
