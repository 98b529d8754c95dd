"""How far off is the end effector a latent-only planner sees? On held-out episodes, the world
model's joint decoder applied to (a) the encoded latents z_t and (b) the open-loop rollout
z_hat_{t+k} (k = 1..H, the recorded actions, as the planner rolls out), through the robot's
FK, against the recorded joints' end-effector position: how precisely the latent locates the
end effector, which TACTIC-L (no kinematic rollout, no end-effector term) has to rely on.

    OMP_NUM_THREADS=1 python scripts/wm_ee_error.py checkpoints/maze/world_model_cpu.ckpt data/maze

Prints JSON: per horizon step the median / p90 end-effector position error (cm) and the
share of frames within the task's success tolerance, beside the motion of the end effector
over the same k steps (how much the candidates differ, for scale).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from tactic import keys


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("dataset")
    p.add_argument("--batches", type=int, default=20, help="validation batches of 32 windows")
    p.add_argument("--robot", default="kinova3")
    p.add_argument("--tolerance", type=float, default=0.04, help="m (the Maze's success_pos)")
    a = p.parse_args()
    from tactic.data.datamodule import EpisodeDataModule
    from tactic.models import WorldModel
    from tactic.robots import load_robot

    torch.manual_seed(0)
    m = WorldModel.load(a.checkpoint).eval()
    L, H = m.hparams.context, 8
    dm = EpisodeDataModule(root=a.dataset, context=L, horizon=H, batch_size=32, seed=0)
    dm.setup("validate")
    robot = load_robot(a.robot)
    ee = lambda q: robot.ee_pose(q.double())[0]  # noqa: E731  (..., 3) m
    enc, roll, motion = [], [], []
    with torch.no_grad():
        for i, batch in enumerate(dm.val_dataloader()):
            if i == a.batches:
                break
            z = m.encode(batch)  # (B, L + H, d)
            c = m.embed_actions(batch.get(keys.ACTION))
            z_hat = m.predictor.rollout(z[:, :L], c[:, :-1])  # (B, H, d)
            q = batch.get(keys.Q)[:, L:].double()  # (B, H, n)
            p_true = ee(q)
            enc.append((ee(m.decode_q(z[:, L:])) - p_true).norm(dim=-1))
            roll.append((ee(m.decode_q(z_hat)) - p_true).norm(dim=-1))
            p_now = ee(batch.get(keys.Q)[:, L - 1 : L].double())
            motion.append((p_true - p_now).norm(dim=-1))
    enc, roll, motion = (torch.cat(x).numpy() * 100 for x in (enc, roll, motion))  # cm
    tol = 100 * a.tolerance
    out = {"windows": int(len(enc)), "tolerance_cm": tol, "steps": {}}
    for k in (1, 2, 4, 8):
        e, r, mo = enc[:, k - 1], roll[:, k - 1], motion[:, k - 1]
        out["steps"][k] = {
            "decoded_from_encoding_cm": [float(np.median(e)), float(np.quantile(e, 0.9))],
            "decoded_from_rollout_cm": [float(np.median(r)), float(np.quantile(r, 0.9))],
            "rollout_within_tolerance": float((r <= tol).mean()),
            "true_motion_over_k_cm": [float(np.median(mo)), float(np.quantile(mo, 0.9))],
        }
    out["command"] = f"python scripts/wm_ee_error.py {a.checkpoint} {a.dataset}"
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
