# Goal-conditioned IQL value for Bed Bathing over the latents of
# checkpoints/bed-bathing/world_model_cpu.ckpt, the Maze's recipe (configs/maze/value_iql_v1.yaml)
# on data/bed_bathing (bash scripts/train_bed_bathing_v1.sh).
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
        name: bed_bathing_value_iql_v1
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
    root: data/bed_bathing
    world_model: checkpoints/bed-bathing/world_model_cpu.ckpt
    batch_size: 256
    val_fraction: 0.1
    reward_scale: 0.1  # m: r_t = -(goal distance / 0.1 m)^2
