"""Per modality, on held-out windows: the latent's spread, its change over 1 and 8 steps
(copy-last error), the model's step-8 error, and the spread of the predicted step-8 latent
when the executed actions are perturbed by one dataset std per step (RMS per dimension).

    OMP_NUM_THREADS=1 python scripts/wm_action_response.py CKPT DATASET
"""

import sys

import torch

from tactic import keys
from tactic.data.datamodule import EpisodeDataModule
from tactic.models import WorldModel


def main(ckpt: str, root: str, n_states: int = 32, n_cand: int = 16, H: int = 8) -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    m = WorldModel.load(ckpt)
    L = m.context
    dm = EpisodeDataModule(root=root, context=L, horizon=H, batch_size=64, seed=0)
    dm.setup()
    batch = next(iter(dm.val_dataloader()))
    with torch.no_grad():
        z = m.encode(batch)  # (B, T, d)
        a = batch[keys.ACTION]
        zh = m.predictor.rollout(z[:, :L], m.embed_actions(a)[:, :-1])  # (B, H, d)
        sd = torch.tensor(m.hparams.action_std)
        spreads = []
        for b in range(min(z.shape[0], n_states)):
            acts = a[b : b + 1, :-1].expand(n_cand, -1, -1).clone()
            acts[:, L - 1 :] += torch.randn(n_cand, H, acts.shape[-1]) * sd
            zz = m.rollout(z[b : b + 1, :L], acts[:, L - 1 :], acts[:1, : L - 1])
            spreads.append(zz[:, -1].std(0))
        spread = torch.stack(spreads).mean(0)
    var = z.flatten(0, 1).var(0)
    err8 = (zh[:, -1] - z[:, L + H - 1]).pow(2).mean(0)
    chg1 = (z[:, L] - z[:, L - 1]).pow(2).mean(0)
    chg8 = (z[:, L + H - 1] - z[:, L - 1]).pow(2).mean(0)
    print(f"{'block':8s} {'std':>7s} {'chg1':>7s} {'chg8':>7s} {'err8':>7s} {'spread':>7s}")
    segs = {**m.encoder.segments(), "all": slice(0, m.latent_dim)}
    for name, s in segs.items():
        print(f"{name:8s} {var[s].mean().sqrt():7.3f} {chg1[s].mean().sqrt():7.3f} "
              f"{chg8[s].mean().sqrt():7.3f} {err8[s].mean().sqrt():7.3f} {spread[s].mean():7.4f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
