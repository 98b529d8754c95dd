"""Time the CPU V-JEPA 2-AC pieces of configs/reach/vjepa_ac_cpu.yaml (untrained weights:
the speed does not depend on them): encoding one frame, one predictor rollout of N candidates,
and one CEM planning call. Prints the minimum and the median over repeats (the minimum is
the undisturbed cost on a shared machine).

    OMP_NUM_THREADS=1 python scripts/vjepa_timing.py --samples 100 --horizon 4 --iterations 4
    OMP_NUM_THREADS=1 python scripts/vjepa_timing.py --released vitg   # the encoder alone

``--released vitl|vitg`` times one 256 px frame through the architecture of the released
``facebook/vjepa2-vitl-fpc64-256`` / ``vjepa2-vitg-fpc64-256`` encoders (random weights).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
import yaml
from tensordict import TensorDict

from tactic import keys
from tactic.models.vjepa_ac import VJEPA2AC
from tactic.planners.cem import CEM, CEMConfig
from tactic.planners.hybrid_goal import HybridGoalConfig, HybridGoalCost
from tactic.planners.vjepa import VJEPARollout
from tactic.robots import load_robot

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "reach" / "vjepa_ac_cpu.yaml"
# the released encoders' architectures (VJEPA2Config's defaults are the ViT-L)
RELEASED = {
    "vitl": dict(crop_size=256, frames_per_clip=64),
    "vitg": dict(
        crop_size=256,
        frames_per_clip=64,
        hidden_size=1408,
        num_hidden_layers=40,
        num_attention_heads=22,
        mlp_ratio=48 / 11,
    ),
}


def timed(fn, repeats: int) -> tuple[float, float]:
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return min(ts), statistics.median(ts)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="kinova3")
    p.add_argument("--samples", type=int, default=100)
    p.add_argument("--horizon", type=int, default=4)
    p.add_argument("--iterations", type=int, default=4)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument(
        "--released",
        choices=sorted(RELEASED),
        default=None,
        help="time only a released encoder's architecture on one 256 px frame",
    )
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    if a.released:
        from tactic.models.vjepa import VJEPA2Encoder

        enc = VJEPA2Encoder(config=RELEASED[a.released])
        frame = torch.randint(0, 256, (256, 256, 3), dtype=torch.uint8)
        with torch.inference_mode():
            lo, med = timed(lambda: enc.encode(frame), max(1, a.repeats // 3))
        n = sum(p.numel() for p in enc.parameters())
        print(
            f"{a.released}: {n:,} parameters; encode one frame min {lo:.0f} ms, median {med:.0f} ms"
        )
        return
    args = yaml.safe_load(CONFIG.read_text())["model"]["init_args"]
    robot = load_robot(a.robot).float()
    n = robot.n_dof
    model = VJEPA2AC(n_dof=n, context=8, horizon=16, **args).eval()
    rgb = torch.randint(0, 256, (a.image_size, a.image_size, 3), dtype=torch.uint8)
    rollout = VJEPARollout(robot, model, control_dt=0.025)
    obs = TensorDict({keys.OBS: {"rgb": rgb, "q": torch.zeros(n)}}, [])
    for _ in range(model.frame_stride * model.context_frames):
        rollout.observe(obs, torch.zeros(n))
    rollout.set_goal(obs)
    state = TensorDict({keys.Q: torch.zeros(n), keys.GOAL_POS: torch.tensor([0.4, 0.0, 0.3])}, [])
    u = torch.randn(a.samples, a.horizon, n)
    cost = HybridGoalCost(robot, HybridGoalConfig(w_ee=1.0), dt=rollout.frame_dt)
    cem = CEM(robot, rollout, cost, CEMConfig(horizon=a.horizon, n_samples=a.samples,
                                             iterations=a.iterations))  # fmt: skip
    with torch.inference_mode():
        rows = {
            "encode one frame": timed(lambda: model.encode_frames(rgb), a.repeats),
            f"rollout N={a.samples} H={a.horizon}": timed(
                lambda: rollout.rollout(state, u), a.repeats
            ),
        }
    rows[f"CEM call ({a.iterations} iterations)"] = timed(lambda: cem.plan(state), a.repeats)
    n_enc = sum(p.numel() for p in model.encoder.parameters())
    n_pred = sum(p.numel() for p in model.predictor.parameters())
    sizes = f"{model.tokens_per_frame} tokens of width {model.latent_dim} per frame"
    print(f"encoder {n_enc:,} parameters, predictor {n_pred:,}; {sizes}; "
          f"context {model.context_frames} frames")  # fmt: skip
    for name, (lo, med) in rows.items():
        print(f"{name:32s} min {lo:8.1f} ms   median {med:8.1f} ms")


if __name__ == "__main__":
    main()
