"""The held-out table of a world model's model card from its training run's metrics.csv.

    python scripts/card_metrics.py runs/world_model_notac_v1/version_0/metrics.csv

Prints, for the last validation epoch, latent MSE against copy-last and the joint / contact
decoder metrics at steps 1/2/4/8 (markdown), plus the encoded-latent figures.
"""

import csv
import sys


def main(path: str) -> None:
    with open(path) as f:
        rows = [r for r in csv.DictReader(f) if r.get("val/latent_mse_h1")]
    if not rows:
        raise SystemExit(f"{path}: no validation rows")
    r = rows[-1]

    def g(k):
        v = r.get(k, "")
        return float(v) if v not in ("", None) else float("nan")

    print(f"epoch {r['epoch']}, step {r['step']}")
    print("| step k | latent MSE | copy-last | ratio | joint error (rad) | contact F1 @0.5 "
          "| contact AUROC |")
    print("|---|---|---|---|---|---|---|")
    for k in (1, 2, 4, 8):
        m, c = g(f"val/latent_mse_h{k}"), g(f"val/latent_mse_copy_h{k}")
        print(f"| {k} | {m:.4f} | {c:.4f} | {m / c:.2f} | {g(f'val/joint_err_h{k}'):.3f} | "
              f"{g(f'val/contact_f1_h{k}'):.2f} | {g(f'val/contact_auroc_h{k}'):.2f} |")
    print(f"encoded: joint error {g('val/joint_err_enc'):.3f} rad, contact F1 "
          f"{g('val/contact_f1_enc'):.2f}, AUROC {g('val/contact_auroc_enc'):.2f}; "
          f"best-threshold F1 {g('val/contact_f1_best'):.2f}, "
          f"contact rate {g('val/contact_rate'):.4f}")


if __name__ == "__main__":
    main(sys.argv[1])
