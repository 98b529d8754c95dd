# TACTIC world model for Bed Bathing (task `bed-bathing`): the redesigned Maze's recipe
# (configs/maze/world_model_cpu_v1.yaml, same sizes, budget and seed) on the task's paper-preset data:
#   tactic collect --task bed-bathing --preset paper --workers 2 --out data/bed_bathing
#   bash scripts/train_bed_bathing_v1.sh      # this, the goal scale, the draft and the value
seed_everything: 0
trainer:
  max_epochs: 6
  max_time: "00:00:50:00"   # stop after 50 min even if the epochs are not done
  accelerator: cpu
  devices: 1
  log_every_n_steps: 10
  gradient_clip_val: 1.0
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: bed_bathing_world_model_cpu_v1
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # the latest epoch, and last.ckpt
        save_top_k: 1
        save_last: true
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # the best epoch on held-out episodes
        monitor: val/latent_rel_mse  # scale-free (the latent scale is learned)
        filename: best-{epoch}-{step}
        save_top_k: 1
model:
  class_path: tactic.models.WorldModel
  init_args:
    backbone: vit             # a name in tactic.models.encoders.BACKBONES
    vit_patch_size: 16        # 4 x 4 patches of a 64 px image
    vit_dim: 64
    vit_depth: 2
    vit_heads: 2
    vision_dim: 96            # 3 x 96 + 48 + (48 + 21 raw) = d_z = 405
    tactile_dim: 48
    proprio_dim: 48
    use_tactile: true
    use_mask: true
    action_dim: 10            # d_a
    action_input: true
    modality_balance: true
    proprio_raw: true
    block_norm: true
    pred_dim: 128
    pred_depth: 2
    pred_heads: 4
    k_roll: 8                 # K_roll = H
    rollout_weight: 0.25      # lambda_k
    contact_pos_weight: 3.0   # ~1% of taxel-steps are contacts in maze_small; 1.0 is the paper's plain BCE
    lr: 0.002                 # paper: 5e-4 over 100 epochs; a short CPU run needs a larger step
    backbone_lr: 0.0005       # a slower vision backbone keeps the latent targets steadier
    cosine: true
    weight_decay: 0.01
data:
  class_path: tactic.data.datamodule.EpisodeDataModule
  init_args:
    root: data/bed_bathing           # the task's paper preset
    context: 3                # L, linked into the model
    horizon: 8                # H, linked into the model
    batch_size: 32            # B
    val_fraction: 0.1         # held-out episodes of each kind
    stride: 16                # every 16th window (random phase per epoch): ~400 steps an epoch
    num_workers: 0
    seed: 0
