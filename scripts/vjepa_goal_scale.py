"""How the latent goal energy of a V-JEPA encoder compares with the end-effector goal distance
along stored episodes: a first scale for the hybrid weight w_ee (1/m).

For each episode, every frame's energy ``mean|z_t - z_T|`` to the episode's last frame (the
goal image of a successful expert episode) is paired with the end-effector distance
``||p_t - p_T||``; printed: their Spearman correlation and the median ratio energy / distance
over frames more than 5 cm from the end.

    OMP_NUM_THREADS=1 python scripts/vjepa_goal_scale.py data/reach --kind expert
    OMP_NUM_THREADS=1 python scripts/vjepa_goal_scale.py data/reach --encoder-path /path/to/vjepa2
"""

from __future__ import annotations

import argparse

import torch
import yaml

from tactic import keys
from tactic.data.storage import EpisodeStore
from tactic.models.vjepa import VJEPA2Encoder
from tactic.planners.hybrid_goal import latent_goal_energy


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    ra, rb = a.argsort().argsort().double(), b.argsort().argsort().double()
    return float(torch.corrcoef(torch.stack([ra, rb]))[0, 1])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", help="a dataset folder (tactic collect --out)")
    p.add_argument("--kind", default="expert", help="episode kind (expert | random)")
    p.add_argument("--encoder-path", default=None, help="a V-JEPA 2 folder (default: the CPU one)")
    p.add_argument("--config", default="configs/reach/vjepa_ac_cpu.yaml")
    p.add_argument("--stride", type=int, default=4, help="rows between frames")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    init = yaml.safe_load(open(a.config).read())["model"]["init_args"]
    if a.encoder_path:
        enc = VJEPA2Encoder(a.encoder_path)
    else:
        enc = VJEPA2Encoder(config=init["encoder_config"], seed=init["encoder_seed"],
                            crop_fraction=init["crop_fraction"])  # fmt: skip
    store = EpisodeStore(a.root, kinds=(a.kind,))
    for name, td in zip(store.names, store.episodes, strict=True):
        td = td[:: a.stride]
        with torch.inference_mode():
            z = enc.encode(td.get(keys.RGB))  # (T, P, d)
        e = latent_goal_energy(z, z[-1])
        d = (td.get(keys.EE_POS) - td.get(keys.EE_POS)[-1]).norm(dim=-1)
        far = d > 0.05
        ratio = float((e[far] / d[far]).median()) if far.any() else float("nan")
        print(f"{name}: {len(e)} frames, EE distance {float(d.max()):.3f} m at most, energy "
              f"{float(e.max()):.3f} at most; Spearman(energy, distance) {spearman(e, d):.2f}; "
              f"median energy / distance {ratio:.2f} per m")  # fmt: skip


if __name__ == "__main__":
    main()
