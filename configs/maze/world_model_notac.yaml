# TACTIC-NoTac ablation: world_model_cpu.yaml without the taxel encoder (d_z = 3 x 96 + 48).
#   tactic fit --config configs/maze/world_model_notac.yaml
# (the paper-sized ablation: world_model.yaml with --model.init_args.use_tactile false)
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
        name: world_model_notac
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
    vision_dim: 96
    tactile_dim: 48
    proprio_dim: 48
    use_tactile: false        # TACTIC-NoTac
    use_mask: true
    action_dim: 10
    pred_dim: 128
    pred_depth: 2
    pred_heads: 4
    k_roll: 2
    rollout_weight: 0.25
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
