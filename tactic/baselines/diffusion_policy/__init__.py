"""Diffusion Policy (Chi et al., RSS 2023): the ``diffusion-policy`` baseline controller.

- :mod:`~tactic.baselines.diffusion_policy.unet`: the conditional 1-D temporal U-Net
  (FiLM residual blocks, GroupNorm / Mish) that predicts the noise of an action chunk;
- :mod:`~tactic.baselines.diffusion_policy.data`: observation histories and action chunks of
  the expert episodes (``DiffusionPolicyDataModule``);
- :mod:`~tactic.baselines.diffusion_policy.modeling`: ``DiffusionPolicy``, the LightningModule
  (encoders, DDPM training, DDIM sampling, EMA, normalisation inside the checkpoint);
- :mod:`~tactic.baselines.diffusion_policy.controller`: the receding-horizon controller,
  registered as ``diffusion-policy``.

Train with ``tactic fit --config configs/maze/diffusion_policy.yaml``; differences from the
authors' implementation are listed in ``docs/baselines.md``. The modeling module imports
``diffusers``; this package and the controller registration do not.
"""
