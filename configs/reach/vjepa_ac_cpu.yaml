# V-JEPA 2-AC-style action-conditioned predictor on a frozen V-JEPA 2 encoder, sized for a
# 2-core CPU (tactic.models.vjepa_ac; docs/pretrained.md).
#   tactic fit --config configs/reach/vjepa_ac_cpu.yaml                 # data/reach
#   tactic fit --config configs/reach/vjepa_ac_cpu.yaml --data.init_args.root /my/reach/data
# Encoder: the V-JEPA 2 architecture at 64 px (4 x 4 patches of width 128, 4 layers), frozen
# at its seeded random initialisation (no pretraining: the released ViT-g takes 4.4 s per frame
# on one core here, scripts/vjepa_timing.py --released vitg). For the released weights add
#   --model.init_args.encoder_path /path/to/vjepa2-vitg-fpc64-256 --model.init_args.crop_fraction 0.875
# (a named folder takes precedence over encoder_config and must exist; collect 256 px images
# for it; docs/pretrained.md). Predictor: 4 blocks of width 64 (V-JEPA 2-AC: 24 of 1024), sized so
# that CEM plans on one core (scripts/vjepa_timing.py). Frames every 4th row (40 Hz rows ->
# 10 Hz frames); a window of 8 + 16 rows holds 6 frames: 2 context frames, 4 predicted (the
# planner's horizon). Loss: teacher forcing + 2-step
# rollout, L1 on layer-normalised latents. Action statistics and L, H are linked from the
# DataModule (tactic.cli.fit); n_dof is the length of the action statistics.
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
        name: vjepa_ac_cpu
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
  class_path: tactic.models.vjepa_ac.VJEPA2AC
  init_args:
    encoder_path: null
    encoder_config:           # tactic.models.vjepa.VJEPA2Encoder.SMALL
      crop_size: 64
      patch_size: 16
      tubelet_size: 2
      frames_per_clip: 2
      hidden_size: 128
      num_hidden_layers: 4
      num_attention_heads: 4
      mlp_ratio: 4.0
      pred_hidden_size: 32      # V-JEPA 2's own masked predictor: built, then dropped
      pred_num_hidden_layers: 1
      pred_num_attention_heads: 2
      pred_num_mask_tokens: 1
      num_pooler_layers: 1
    encoder_seed: 0
    crop_fraction: 1.0        # the whole 64 px image (the processor's 224/256 zooms in)
    normalize_latents: true
    frame_stride: 4           # rows per frame
    pred_dim: 64              # V-JEPA 2-AC: 1024
    pred_depth: 4             # V-JEPA 2-AC: 24
    pred_heads: 4             # V-JEPA 2-AC: 16
    rollout_steps: 2          # V-JEPA 2-AC: 2
    rollout_weight: 1.0
    lr: 0.0005
    weight_decay: 0.04
    warmup_steps: 100
    cosine: true
data:
  class_path: tactic.data.datamodule.EpisodeDataModule
  init_args:
    root: data/reach          # a `tactic collect --task reach` output folder
    context: 8                # L rows, linked into the model (2 frames)
    horizon: 16               # H rows, linked into the model (4 frames)
    batch_size: 16            # B
    val_fraction: 0.1         # held-out episodes of each kind
    stride: 4                 # every 4th window start (random phase per epoch)
    num_workers: 0
    seed: 0
