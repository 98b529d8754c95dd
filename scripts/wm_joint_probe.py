"""Is q in the latent? A fresh joint decoder fitted on frozen latents of the training
episodes, tested on the held-out ones, from all of z_t, the proprioceptive block, and (for a
model with ``proprio_raw``) the raw joint features alone; beside the model's own decoder and
the mean predictor.

    OMP_NUM_THREADS=1 python scripts/wm_joint_probe.py CKPT DATASET
"""

import sys

import torch

from tactic import keys
from tactic.data.datamodule import EpisodeDataModule
from tactic.models import WorldModel
from tactic.models.heads import JointDecoder, joints_to_sincos, sincos_to_joints, wrap_angle


def main(ckpt: str, root: str, steps: int = 1500, every: int = 3) -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    m = WorldModel.load(ckpt)
    dm = EpisodeDataModule(root=root, context=m.context, horizon=1, seed=0)

    def encode(ids):
        zs, qs = [], []
        with torch.no_grad():
            for i in ids:
                td = dm.store[i][::every]
                n = td.batch_size[0]
                zs.append(torch.cat([m.encode(td[j : j + 256]) for j in range(0, n, 256)]))
                qs.append(td.get(keys.Q))
        return torch.cat(zs), torch.cat(qs)

    zt, qt = encode(dm.train_episodes)
    zv, qv = encode(dm.val_episodes)
    blocks = {"all": slice(None), "proprio": m.encoder.segments()["proprio"]}
    if m.hparams.get("proprio_raw"):
        blocks["raw"] = slice(-3 * qt.shape[1], None)
    with torch.no_grad():
        own = wrap_angle(sincos_to_joints(m.decode_joints(zv)) - qv).abs().mean()
    mean = wrap_angle(qv - qt.mean(0)).abs().mean()
    for name, sl in blocks.items():
        dec = JointDecoder(zt[:, sl].shape[1], qt.shape[1])
        opt = torch.optim.Adam(dec.parameters(), 1e-3)
        for _ in range(steps):
            idx = torch.randint(0, len(zt), (256,))
            loss = (dec(zt[idx][:, sl]) - joints_to_sincos(qt[idx])).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            err = wrap_angle(sincos_to_joints(dec(zv[:, sl])) - qv).abs().mean()
        print(f"{name}: fresh decoder {err:.3f} rad; model's decoder {own:.3f}; mean {mean:.3f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
