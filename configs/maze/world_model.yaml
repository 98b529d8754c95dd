# TACTIC world model at the paper's size (Appendix D): frozen DINOv3 ViT-S/16, 6-block / 384-wide
# / 8-head AdaLN predictor, AdamW lr 5e-4, batch 32, 100 epochs. Needs a GPU and the DINOv3
# weights in Hugging Face format (config.json + model.safetensors of
# facebook/dinov3-vits16-pretrain-lvd1689m) in checkpoints/dinov3-vits16-pretrain-lvd1689m/,
# and `pip install 'tactic[dinov3]'`.
#   tactic fit --config configs/maze/world_model.yaml
seed_everything: 0
trainer:
  max_epochs: 100           # paper: 100 epochs
  accelerator: auto
  devices: 1
  precision: 32-true
  log_every_n_steps: 50
  gradient_clip_val: 1.0
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: world_model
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
    backbone: dinov3          # a name in tactic.models.encoders.BACKBONES
    backbone_path: checkpoints/dinov3-vits16-pretrain-lvd1689m
    freeze_backbone: true     # DINOv3 features as in the paper; projections and heads train
    pool: cls_mean
    image_resize: 224         # DINOv3's pretraining resolution (14 x 14 patches of 16 px)
    vision_dim: 96            # 3 x 96 + 48 + 48 = d_z = 384
    tactile_dim: 48
    proprio_dim: 48
    use_tactile: true
    use_mask: true
    action_dim: 10            # d_a
    pred_dim: 384             # predictor hidden size
    pred_depth: 6             # predictor blocks
    pred_heads: 8             # attention heads
    k_roll: 2                 # K_roll
    rollout_weight: 0.25      # lambda_k
    lr: 0.0005                # AdamW, predictor
    weight_decay: 0.01
    cosine: true
data:
  class_path: tactic.data.datamodule.EpisodeDataModule
  init_args:
    root: data/maze          # a `tactic collect` output folder (paper volume)
    context: 3                # L, linked into the model
    horizon: 8                # H, linked into the model
    batch_size: 32            # B
    val_fraction: 0.1         # held-out episodes of each kind
    stride: 1
    num_workers: 0
    seed: 0
