# Goal-conditioned IQL terminal value of TACTIC-NoTac for the redesigned Maze, on latents of
# checkpoints/maze/world_model_notac.ckpt over data/maze.
#   tactic fit --config configs/maze/value_iql_notac_v1.yaml
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: cpu
  devices: 1
  log_every_n_steps: 10
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: value_iql_notac_v1
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
model:
  class_path: tactic.models.value.GoalConditionedIQL
  init_args:
    hidden: 256
    dropout: 0.1      # p
    tau: 0.7          # expectile
    gamma: 0.99
    polyak: 0.005     # alpha
    lr: 0.0003        # AdamW
    beta_awr: 3.0     # beta_AWR
    progress_dim: 5   # progress heads on the dataset's xi (tactic.data.schema.PROGRESS)
data:
  class_path: tactic.models.value.LatentTransitionDataModule
  init_args:
    root: data/maze
    world_model: checkpoints/maze/world_model_notac.ckpt
    batch_size: 256
    val_fraction: 0.1
    reward_scale: 0.1  # m: r_t = -(goal distance / 0.1 m)^2
