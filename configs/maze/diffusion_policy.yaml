# Diffusion Policy baseline (Chi et al. 2023), behaviour cloning on the expert episodes only.
#   tactic fit --config configs/maze/diffusion_policy.yaml
# Conditional 1-D temporal U-Net over chunks of T_p = 32 commands at 40 Hz (0.8 s), T_o = 2
# observations, T_a = 8 commands executed per chunk; DDPM training (100 steps, squared-cosine
# betas, epsilon), DDIM inference (10 steps), EMA of the weights. Sized for a 2-core CPU:
# U-Net 24/48/96 channels (the original: 512/1024/2048 with images). Where and why ours
# differs from the reference implementation: docs/baselines.md.
# image_size, n_taxels and qd_std (its length gives n_dof) are linked from the DataModule
# (tactic.cli.fit); the normalisation statistics are copied from data.stats when training
# starts and travel inside the checkpoint.
seed_everything: 0
trainer:
  max_epochs: 20
  max_time: "00:00:14:00"     # wall-clock guard for the CPU run
  accelerator: cpu
  devices: 1
  log_every_n_steps: 10
  check_val_every_n_epoch: 2
  gradient_clip_val: 1.0
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: runs
        name: diffusion_policy
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
model:
  class_path: tactic.baselines.diffusion_policy.modeling.DiffusionPolicy
  init_args:
    obs_horizon: 2            # T_o (original 2)
    pred_horizon: 32          # T_p: 0.8 s at 40 Hz (original 16 at 10 Hz = 1.6 s)
    action_horizon: 8         # T_a: 0.2 s executed per chunk (original 8 at 10 Hz)
    use_images: true
    use_tactile: true
    image_channels: [16, 32, 32]
    image_dim: 64
    tactile_dim: 32
    taxel_channels: 8
    down_dims: [24, 48, 96]   # original [512, 1024, 2048] (image policies)
    step_dim: 64              # original 128
    kernel_size: 5            # original 5
    groups: 8                 # original 8
    train_steps: 100          # K, DDPM steps (original 100)
    beta_schedule: squaredcos_cap_v2
    inference_steps: 10       # DDIM steps (original DDPM 100; DDIM configs 8-16)
    lr: 0.0003                # original 1e-4 over ~3000 epochs; a 14-minute run needs a larger step
    betas: [0.95, 0.999]
    weight_decay: 1.0e-6
    warmup_steps: 100         # original 500 (of ~10^5 steps)
    use_ema: true
    ema_power: 0.75
    ema_max: 0.9999
data:
  class_path: tactic.baselines.diffusion_policy.data.DiffusionPolicyDataModule
  init_args:
    root: data/maze_v1_40     # a `tactic collect` output folder; expert episodes only
    obs_horizon: 2            # T_o, must equal model.obs_horizon
    pred_horizon: 32          # T_p, must equal model.pred_horizon
    batch_size: 64            # original 64
    val_fraction: 0.1
    kinds: [expert]
    stride: 1
    val_stride: 4
    num_workers: 0
    seed: 0
