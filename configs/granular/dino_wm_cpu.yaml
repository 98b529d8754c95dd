# DINO-WM-style world model for Granular: frozen DINOv2 patch features, a frame-causal
# predictor with the action and state embeddings added to every patch token, and a particle
# readout trained on the stored sphere centres (tactic.models.dino_wm; docs/pretrained.md).
#   tactic collect --task granular --preset small --out data/granular
#   tactic fit --config configs/granular/dino_wm_cpu.yaml                  # data/granular
#   tactic fit --config configs/granular/dino_wm_cpu.yaml --data.init_args.root data/granular_ci \
#       --trainer.max_epochs 1                                             # the ci smoke run
# Encoder: the DINOv2 architecture at 64 px (8 x 8 patches of width 96, 4 layers), frozen at
# its seeded random initialisation (DinoEncoder.SMALL; no pretraining on these machines). For
# the released DINO-WM encoder (ViT-S/14, 16 x 16 patches of width 384 at 224 px) add
#   --model.init_args.encoder_path /path/to/dinov2-small --model.init_args.crop_fraction 0.875
# (collect 224 px or larger images for it; docs/pretrained.md). Predictor: 4 blocks of width 64
# (DINO-WM: 6 of 384). Frames every 4th row (40 Hz rows -> 10 Hz frames; DINO-WM's granular
# frameskip is 5); a window of 8 + 16 rows holds 6 frames: 2 context frames, 4 predicted.
# Loss: teacher forcing + 1-step rollout, L1 on layer-normalised latents, + the readout's
# Chamfer distance (m) on the encoded true frames. Action statistics and L, H are linked from
# the DataModule (tactic.cli.fit); n_dof is the length of the action statistics.
seed_everything: 0
trainer:
  max_epochs: 20
  accelerator: cpu
  devices: 1
  log_every_n_steps: 10
  gradient_clip_val: 1.0
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: dino_wm_cpu
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # the latest epoch, and last.ckpt
        save_top_k: 1
        save_last: true
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:                # the best epoch on held-out episodes
        monitor: val/rollout_rel  # open-loop rollout L1 / copy-last L1 (scale-free)
        filename: best-{epoch}-{step}
        save_top_k: 1
model:
  class_path: tactic.models.dino_wm.DinoWM
  init_args:
    encoder_path: null
    encoder_config:           # tactic.models.dino.DinoEncoder.SMALL (a Dinov2Config)
      image_size: 64
      patch_size: 8
      hidden_size: 96
      num_hidden_layers: 4
      num_attention_heads: 4
      mlp_ratio: 4
    encoder_seed: 0
    crop_fraction: 1.0        # the whole 64 px image (the processor's 224/256 zooms in)
    normalize_latents: true
    frame_stride: 4           # rows per frame
    pred_dim: 64              # DINO-WM: 384
    pred_depth: 4             # DINO-WM: 6
    pred_heads: 4             # DINO-WM: 16
    rollout_steps: 1          # 0: DINO-WM's pure teacher forcing
    rollout_weight: 1.0
    n_readout: 64             # K points per predicted particle set (the scene has 200)
    readout_dim: 64
    readout_heads: 4
    readout_center: [0.52, 0.0]   # m, the camera's view centre (docs/tasks.md)
    readout_extent: [0.3, 0.3]    # m, half-widths of the box the points may lie in
    particle_height: 0.01     # m, the sphere radius
    readout_weight: 10.0      # Chamfer (m, ~0.01-0.05) scaled to the latent L1's order
    lr: 0.0005
    weight_decay: 0.04
    warmup_steps: 100
    cosine: true
data:
  class_path: tactic.data.datamodule.EpisodeDataModule
  init_args:
    root: data/granular       # a `tactic collect --task granular` output folder
    context: 8                # L rows, linked into the model (2 frames)
    horizon: 16               # H rows, linked into the model (4 frames)
    batch_size: 16            # B
    val_fraction: 0.1         # held-out episodes of each kind
    stride: 4                 # every 4th window start (random phase per epoch)
    num_workers: 0
    seed: 0
