"""Speed of the world model: encoder, predictor and draft rollouts, training throughput.

Every function returns a JSON-ready dict (times in ms unless a key says otherwise), measured
on whatever machine runs it; :func:`tactic.bench.timing.machine` describes it. FLOPs are counted
by ``torch.utils.flop_counter`` (matmuls, convolutions, attention; elementwise ops are free),
so ``measured / (flops / matmul_rate)`` says how far a call is from matmul-bound.

    from tactic.bench.world_model import bench_world_model
    bench_world_model()                                   # CPU config, random weights
    bench_world_model(checkpoint="checkpoints/world_model_cpu.ckpt",
                      draft="checkpoints/draft_cpu.ckpt")  # a checkpoint alone
    bench_world_model(config="my_configs/world_model_cpu.yaml")  # an installed package

Model sizes without a checkpoint come from a training config (``model.init_args`` of a
``tactic fit`` YAML). The configs ship with a source checkout (``configs/maze/``), not with an
installed package: there, pass the config file's path.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
import yaml
from torch.utils.flop_counter import FlopCounterMode

from tactic.bench.timing import machine, median_ms

# the configs of a source checkout (absent after a non-editable install: pass a path)
SOURCE_CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "maze"


def _timing_sizes(robot: str | None = None) -> dict:
    """Sizes from the robot and unit action statistics: the model arguments that a
    DataModule would link (timing does not depend on the statistics)."""
    from tactic.robots import load_robot

    rb = load_robot() if robot is None else load_robot(robot)
    n = rb.n_dof
    return {"n_dof": n, "n_taxels": rb.n_taxels, "action_mean": [0.0] * n,
            "action_std": [1.0] * n}  # fmt: skip


def _n_dof(model) -> int:
    """Joints (action size) of a world model, a draft (its teacher's) or a ``_PredictorOnly``."""
    base = getattr(model, "full", None) or getattr(model, "wm", None) or model
    return int(base.action_encoder.mean.shape[-1])


def count_flops(fn: Callable[[], object]) -> int:
    """Forward FLOPs of one call of ``fn`` (2 per multiply-add)."""
    with torch.no_grad(), FlopCounterMode(display=False) as fc:
        fn()
    return int(fc.get_total_flops())


def matmul_rate(n: int = 512, repeats: int = 20) -> dict:
    """Measured float32 matmul rate on (n, n) @ (n, n), GFLOP/s (the roofline of this CPU)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    t = median_ms(lambda: a @ b, repeats=repeats, warmup=3)
    return {"n": n, "gflops": 2 * n**3 / (t["median_ms"] * 1e-3) / 1e9, **t}


def config_model_args(config: str | Path = "world_model_cpu.yaml") -> dict:
    """The ``model.init_args`` of a ``tactic fit`` config.

    Args:
        config: a YAML file, or the bare name of one in the source checkout's
            ``configs/maze/`` (:data:`SOURCE_CONFIGS`; the default, ``world_model_cpu.yaml``,
            is the CPU-sized world model).

    Raises:
        FileNotFoundError: the file is absent (after a non-editable install there is no
            ``configs/`` folder: pass the path of a config file).
    """
    path = Path(config).expanduser()
    if not path.is_file() and path.name == str(config):
        path = SOURCE_CONFIGS / path.name
    if not path.is_file():
        raise FileNotFoundError(
            f"world-model config {config} not found (looked for {path}); the configs/ folder "
            f"ships with a source checkout, not with an installed package: pass the path of "
            f"a config file (e.g. a copy of configs/maze/world_model_cpu.yaml)"
        )
    cfg = yaml.safe_load(path.read_text())
    try:
        return dict(cfg["model"]["init_args"])
    except (KeyError, TypeError):
        raise ValueError(f"{path} has no model.init_args: not a tactic fit config") from None


def _observation(n: int, image_size: int = 64):
    from tactic.testing.models import synthetic_batch

    return synthetic_batch(n, 1, image_size)[:, 0]  # (n,) observations


def bench_encoder(model, batch: tuple[int, ...] = (1, 32), repeats: int = 20) -> dict:
    """Encoder latency and FLOPs per observation (3 images + taxels + joints)."""
    h, _ = model.hparams.image_size
    out = {"backbone": model.hparams.backbone, "image_size": h}
    for n in batch:
        obs = _observation(n, h)
        with torch.no_grad():
            t = median_ms(lambda obs=obs: model.encode(obs), repeats=repeats, warmup=2)
        flops = count_flops(lambda obs=obs: model.encode(obs))
        out[f"batch_{n}"] = {
            **t,
            "ms_per_obs": t["median_ms"] / n,
            "gflops_per_obs": flops / n / 1e9,
        }
    return out


def bench_rollout(model, n: int, horizon: int = 8, repeats: int = 30, rate: float | None = None):
    """``model.rollout`` of N particles over H steps from one shared context."""
    L, d, n_dof = model.context, model.latent_dim, _n_dof(model)
    g = torch.Generator().manual_seed(0)
    z = torch.randn(1, L, d, generator=g)  # (1, L, d_z)
    u = torch.randn(n, horizon, n_dof, generator=g) * 0.3  # (N, H, n_dof) rad/s
    u0 = torch.zeros(1, L - 1, n_dof)

    def fn():
        return model.rollout(z, u, u0)

    with torch.no_grad():
        t = median_ms(fn, repeats=repeats, warmup=3)
    flops = count_flops(fn)
    out = {"particles": n, "horizon": horizon, **t, "gflops": flops / 1e9}
    if rate:
        out["flop_bound_ms"] = flops / (rate * 1e9) * 1e3
        out["measured_over_flop_bound"] = t["median_ms"] / out["flop_bound_ms"]
    return out


def bench_train_throughput(
    model, batch: int = 32, steps: int = 4, window: int = 11, image_size: int = 64
) -> dict:
    """Training windows per second: forward, backward and AdamW step on (batch, window)."""
    from tactic.testing.models import synthetic_batch

    b = synthetic_batch(batch, window, image_size)
    model.train()
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)

    def step():
        loss = model.losses(b)[0]["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    times: list[float] = []
    median_ms(step, steps, warmup=1, samples=times)
    dt = sum(times) / len(times) / 1e3  # mean s per step
    model.eval()
    return {"batch": batch, "window": window, "s_per_step": dt, "windows_per_s": batch / dt}


def dinov3_vits16_encoder(image_size: int = 64, config: str | Path = "world_model.yaml"):
    """A WorldModel whose backbone is the DINOv3 ViT-S/16 architecture (random weights).

    Same architecture as ``facebook/dinov3-vits16-pretrain-lvd1689m`` (hidden 384, 12 layers,
    6 heads, 4 register tokens, patch 16), at the paper config's 224 px input; timing does not
    depend on the weights. ``config``: the paper's model config (see :func:`config_model_args`).
    """
    from tactic.models.encoders import import_transformers
    from tactic.models.world_model import WorldModel

    tf = import_transformers()
    cfg = tf.DINOv3ViTConfig(num_register_tokens=4).to_dict()
    args = {**config_model_args(config), "backbone_path": "/nonexistent"}
    return WorldModel(**args, dinov3_config=cfg, image_size=image_size, **_timing_sizes()).eval()


def bench_world_model(
    checkpoint: str | None = None,
    draft: str | None = None,
    dinov3: bool = True,
    train: bool = True,
    repeats: int = 20,
    config: str | Path = "world_model_cpu.yaml",
    paper_config: str | Path = "world_model.yaml",
) -> dict:
    """All world-model figures of the issue: encoders, rollouts (N = 10, 100; H = 8), draft
    rollout (N = 100), CPU training throughput, and measured / FLOP-bound ratios.

    Args:
        checkpoint: a WorldModel checkpoint (default: the CPU config with random weights).
        draft: a DraftWorldModel checkpoint (default: a random draft on the same model).
        dinov3: also time the DINOv3 ViT-S/16 encoder (needs transformers).
        train: also measure training throughput of the CPU config.
        config: the config of the random-weight model (see :func:`config_model_args`: a
            path, or a name in the source checkout's ``configs/maze/``).
        paper_config: the config of the DINOv3 encoder's model.
    """
    from tactic.models.predictor import DraftPredictor, LatentPredictor
    from tactic.models.world_model import WorldModel

    rate = matmul_rate()
    out: dict = {"machine": machine(), "matmul": rate}
    torch.manual_seed(0)
    if checkpoint:
        wm = WorldModel.load(checkpoint)
    else:
        wm = WorldModel(**config_model_args(config), image_size=64, **_timing_sizes()).eval()
    if draft:
        from tactic.models.draft import DraftWorldModel

        dm = DraftWorldModel.load(draft)
    else:
        dm = _PredictorOnly(wm, DraftPredictor(wm.latent_dim, wm.hparams.action_dim, wm.context))
    out["encoder_vit"] = bench_encoder(wm, repeats=repeats)
    if dinov3:
        dino = dinov3_vits16_encoder(config=paper_config)
        out["encoder_dinov3_vits16"] = bench_encoder(dino, batch=(1,), repeats=max(3, repeats // 4))
    out["rollout_full"] = {
        f"N{n}": bench_rollout(wm, n, repeats=repeats, rate=rate["gflops"]) for n in (10, 100)
    }
    out["rollout_draft"] = {"N100": bench_rollout(dm, 100, repeats=repeats, rate=rate["gflops"])}
    # the paper-sized predictor (6 blocks, 384 wide, 8 heads) on the same latent
    paper = _PredictorOnly(wm, LatentPredictor(wm.latent_dim, wm.hparams.action_dim, wm.context))
    _randomize_zero_init(paper.predictor)
    out["rollout_full_paper_size"] = {
        f"N{n}": bench_rollout(paper, n, repeats=max(5, repeats // 2), rate=rate["gflops"])
        for n in (10, 100)
    }
    if train:
        cpu = WorldModel(**config_model_args(config), image_size=64, **_timing_sizes())
        out["train_cpu_config"] = bench_train_throughput(cpu)
    out["torch_threads"] = torch.get_num_threads()
    return out


def _randomize_zero_init(module: torch.nn.Module) -> None:
    # zero-initialised AdaLN would let the blocks skip no work, but keep timing honest anyway
    for p in module.parameters():
        if p.dim() > 1 and not p.any():
            torch.nn.init.normal_(p, std=0.02)


class _PredictorOnly:
    """A WorldModel's rollout with another predictor (for timing other sizes)."""

    def __init__(self, wm, predictor) -> None:
        self.wm, self.predictor = wm, predictor.eval()
        self.context, self.latent_dim = wm.context, wm.latent_dim

    def rollout(self, z, u, u0=None):
        return self.wm.rollout_with(self.predictor.rollout, z, u, u0)
