"""``tactic demo``: the full TACTIC controller in a few seeded episodes of ``maze-v0``.

The shipped checkpoints were trained on the original Maze (``maze-v0``, 22-pad hardware
skin), so the demo runs there; the redesigned ``maze`` (168-pad simulated skin) needs models
trained on its data (``tactic collect``, ``tactic fit``).

    tactic demo                      # 2 episodes, shipped checkpoints, outputs in demo/
    tactic demo --episodes 5 --out /tmp/demo --controller tactic-k
    tactic demo --checkpoints ~/lab/ckpts                 # another checkpoint directory
    tactic demo --world-model wm.ckpt --draft draft.ckpt  # your own checkpoints

Loads the shipped checkpoints (world model, draft model, IQL value, self-collision
classifier) unless told otherwise, prints the SR / TTC / FV table, and writes the force and
goal-distance plot and a video of the first episode: the scene from outside with the pads
coloured by force, beside the controller's camera and proximity mask, over a force /
goal-distance strip (``--video-size W H`` sets the outside view, default 854 x 480), and a
png still of its strongest contact.
It is ``tactic eval`` with the demo's defaults.
"""

from __future__ import annotations

from tactic.cli.options import (
    VerbParser,
    add_checkpoint_options,
    checkpoint_argv,
    nonnegative_int,
    positive_int,
)


def main(argv: list[str] | None = None) -> int:
    p = VerbParser(prog="tactic demo", description=__doc__)
    p.add_argument("--controller", default="tactic")
    p.add_argument("--episodes", type=positive_int, default=2)
    p.add_argument(
        "--seed", type=nonnegative_int, default=1000, help="first seed (held-out layouts)"
    )
    p.add_argument(
        "--max-steps", type=positive_int, default=400, help="episode limit (10 s at 40 Hz)"
    )
    p.add_argument("--out", default="demo")
    p.add_argument("--no-video", action="store_true")
    p.add_argument(
        "--video-size",
        type=positive_int,
        nargs=2,
        default=[854, 480],
        metavar=("W", "H"),
        help="third-person view of the video, px (default 854 480)",
    )
    add_checkpoint_options(p)
    args = p.parse_args(argv)
    from tactic.cli import eval as eval_cli

    eval_args = [
        "--task",
        "maze-v0",  # the shipped checkpoints were trained on the original Maze (22-pad skin)
        "--controller",
        args.controller,
        "--episodes",
        str(args.episodes),
        "--seed",
        str(args.seed),
        "--out",
        args.out,
        "--max-steps",
        str(args.max_steps),
        *checkpoint_argv(args),
    ]
    if not args.no_video:
        eval_args += ["--video", "--video-size", *map(str, args.video_size)]
    rc = eval_cli.main(eval_args)
    print(
        f"\noutputs in {args.out}/: results.json, episodes.csv, *_forces.png"
        + ("" if args.no_video else ", *.mp4 and its still *.png")
    )
    return rc
