# TACTIC world model (C1 encoders + C3 latent dynamics), sized to train on a 2-core CPU.
#   tactic fit --config configs/maze/world_model_cpu.yaml
# Same objective and structure as the paper's model (world_model.yaml); smaller parts: a small
# ViT trained from scratch instead of DINOv3, a 2-block / 128-wide predictor instead of 6 / 384
# (N = 10 particles roll out H = 8 steps in about 15 ms on this 2-core CPU).
# Action statistics, image size, taxel count, L and H are linked from the DataModule
# (tactic.cli.fit); n_dof is the length of the action statistics (the dataset's robot).
seed_everything: 0
trainer:
  max_epochs: 10
  accelerator: cpu
  devices: 1
  log_every_n_steps: 10
  gradient_clip_val: 1.0
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: world_model_cpu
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
    vision_dim: 96            # 3 x 96 + 48 + 48 = d_z = 384
    tactile_dim: 48
    proprio_dim: 48
    use_tactile: true
    use_mask: true
    action_dim: 10            # d_a
    pred_dim: 128
    pred_depth: 2
    pred_heads: 4
    k_roll: 2                 # K_roll
    rollout_weight: 0.25      # lambda_k
    contact_pos_weight: 3.0   # ~1% of taxel-steps are contacts in maze_small; 1.0 is the paper's plain BCE
    lr: 0.002                 # paper: 5e-4 over 100 epochs; a short CPU run needs a larger step
    backbone_lr: 0.0005       # a slower vision backbone keeps the latent targets steadier
    cosine: true
    weight_decay: 0.01
data:
  class_path: tactic.data.datamodule.EpisodeDataModule
  init_args:
    root: data/maze_small     # a `tactic collect` output folder
    context: 3                # L, linked into the model
    horizon: 8                # H, linked into the model
    batch_size: 32            # B
    val_fraction: 0.1         # held-out episodes of each kind
    stride: 4                 # every 4th window (random phase per epoch): 40 Hz rows are redundant
    num_workers: 0
    seed: 0
