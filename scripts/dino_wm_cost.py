"""What one DINO-WM-style rollout costs on this machine, at the Granular CPU config.

    python scripts/dino_wm_cost.py                     # N = 100 and 32 candidates, H = 4 frames
    python scripts/dino_wm_cost.py --candidates 100 64 32 16 --threads 1

Builds :class:`tactic.models.dino_wm.DinoWM` from ``configs/granular/dino_wm_cpu.yaml`` at
its seeded initialisation (the cost does not depend on the weights), and times
``DinoWM.rollout`` (the cached autoregressive prediction the CEM and MPPI planners call once per
iteration) for each candidate count: the median of ``--repeats`` calls after one warm-up.
Prints JSON. A CEM step costs ``iterations`` such rollouts plus the cost terms.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
import yaml

from tactic.models.dino_wm import DinoWM

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=ROOT / "configs/granular/dino_wm_cpu.yaml")
    p.add_argument("--candidates", type=int, nargs="+", default=[100, 32])
    p.add_argument("--frames", type=int, default=4, help="predicted frames H")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    init = yaml.safe_load(a.config.read_text())["model"]["init_args"]
    n_dof = 7  # the Kinova of the Granular task
    model = DinoWM(action_mean=[0.0] * n_dof, action_std=[0.3] * n_dof, image_size=64,
                   context=8, horizon=16, **init).eval()  # fmt: skip
    P, d, c = model.tokens_per_frame, model.encoder.dim, model.context_frames
    out = {"config": str(a.config.relative_to(ROOT)) if a.config.is_relative_to(ROOT)
           else str(a.config), "predictor_parameters": sum(
               x.numel() for x in model.predictor.parameters()),
           "tokens_per_frame": P, "context_frames": c, "frames": a.frames,
           "threads": a.threads, "rollout_ms": {}}  # fmt: skip
    z, q = torch.randn(1, c, P, d), torch.randn(1, c, n_dof)
    with torch.no_grad():
        for n in a.candidates:
            act, qf = torch.randn(n, a.frames, n_dof), torch.randn(n, a.frames, n_dof)
            model.rollout(z, q, None, act, qf)  # warm-up
            ts = []
            for _ in range(a.repeats):
                t = time.perf_counter()
                model.rollout(z, q, None, act, qf)
                ts.append((time.perf_counter() - t) * 1e3)
            out["rollout_ms"][str(n)] = sorted(ts)[len(ts) // 2]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
