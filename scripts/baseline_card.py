"""The model card of a baseline checkpoint from its training run (tactic.baselines.release).

    python scripts/baseline_card.py RUN_DIR CKPT OUT.md [--command CMD] [--wall-s S] [--budget B]

RUN_DIR is the run's log folder (runs/<name>/version_<n>, with config.yaml and metrics.csv);
CKPT the slim checkpoint the card describes. Every number is read from the run, the
checkpoint and the dataset's index.
"""

import argparse

from tactic.baselines.release import write_card


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("ckpt")
    p.add_argument("out")
    p.add_argument(
        "--command", help="the training command (default: tactic fit --config RUN_DIR/config.yaml)"
    )
    p.add_argument("--wall-s", type=float, help="measured wall time of the training command, s")
    p.add_argument("--budget", help="the wall-clock budget the run was given")
    a = p.parse_args(argv)
    write_card(a.run_dir, a.ckpt, a.out, command=a.command, wall_s=a.wall_s, budget=a.budget)


if __name__ == "__main__":
    main()
