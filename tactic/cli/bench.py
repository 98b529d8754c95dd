"""``tactic bench``: timing benchmarks, printed as JSON (the code: :mod:`tactic.bench`).

tactic bench kinematics            # taxel Jacobians for (100, 8) configurations
tactic bench env [--task granular] # a task's step with and without images (Maze default)
tactic bench kinematics --device cuda --batch 1000 30
tactic bench planner               # TACTIC-K planning step, and peers side by side
tactic bench controller --controller tactic --all-full
tactic bench controller --controller tdmpc2-cpu --task maze --untrained   # no checkpoint shipped
tactic bench world-model-gates     # can the world model help the planner? (docs/world_model.md)
tactic bench world-model-gates --controller tactic-notac --seeds 0 1 --states 40
tactic bench world-model-gates --task maze --seeds 100 101 102 103 104 --candidates 100 \
    --sweep goal=0,0.5,1,2,4 --sweep value=0,1,3,10        # tune weights on non-test seeds
tactic bench goal-scale --world-model CKPT --data ROOT --write   # c_goal in m^2
"""

from __future__ import annotations

import json

from tactic.cli.options import (
    VerbParser,
    add_checkpoint_options,
    checkpoint_dir,
    checkpoint_kwargs,
    nonnegative_int,
    positive_int,
)


def main(argv: list[str] | None = None) -> int:
    from tactic.bench.timing import machine

    p = VerbParser(prog="tactic bench", description=__doc__)
    sub = p.add_subparsers(dest="what", required=True)
    k = sub.add_parser("kinematics", help="batched FK and taxel Jacobians")
    k.add_argument("--batch", type=positive_int, nargs="+", default=[100, 8])
    k.add_argument("--device", default="cpu")
    k.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    k.add_argument("--repeats", type=positive_int, default=50)
    pl = sub.add_parser("planner", help="TACTIC-K planning step, and peers side by side")
    pl.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=[100, 8, 1000, 30],
        help="pairs N H (default: 100 8 1000 30)",
    )
    pl.add_argument(
        "--repeats", type=int, default=None, help="timed steps per size (default: ~1.5 s worth)"
    )
    pl.add_argument("--steps", type=int, default=60, help="closed-loop steps of the comparison")
    pl.add_argument(
        "--trials", type=int, default=3, help="seeded closed loops per planner (cost: mean)"
    )
    pl.add_argument("--no-peers", action="store_true", help="skip torchrl / pytorch_mppi")
    c = sub.add_parser("controller", help="latency breakdown of control steps in the Maze")
    c.add_argument("--controller", default="tactic")
    c.add_argument("--steps", type=positive_int, default=120)
    c.add_argument(
        "--task",
        default="maze-v0",
        help="the task of the episode (default maze-v0: the shipped models' task, so the "
        "default learned controller runs)",
    )
    add_checkpoint_options(c)
    c.add_argument(
        "--all-full",
        action="store_true",
        help="also time the full model scoring every particle (no two-fidelity)",
    )
    c.add_argument(
        "--untrained",
        action="store_true",
        help="time a baseline whose checkpoint is not shipped (tdmpc2, tdmpc2-cpu, dreamerv3) "
        "at the seeded initialisation of its configs/maze/ model (latency only; the JSON "
        "says untrained)",
    )
    e = sub.add_parser("env", help="a task's environment step (default: the Maze)")
    e.add_argument("--steps", type=positive_int, default=100)
    e.add_argument("--image-size", type=positive_int, default=64)
    e.add_argument("--task", default="maze", help="registered task (tactic.envs.ENVS)")
    g = sub.add_parser(
        "world-model-gates",
        help="action sensitivity and ranking signal of a controller's world model",
        description="Closed-loop planning states, the planner's candidate batches scored by "
        "the model and replayed in the simulator (see docs/world_model.md).",
    )
    g.add_argument("--controller", default="tactic")
    g.add_argument("--task", default="maze-v0", help="the shipped models' task (default)")
    g.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    g.add_argument("--states", type=positive_int, default=200, help="planning states in all")
    g.add_argument(
        "--candidates",
        type=nonnegative_int,
        default=20,
        help="candidates replayed per state (0: none; no ranking signal, the cost-term "
        "influence and the model's sensitivity remain)",
    )
    g.add_argument("--every", type=positive_int, default=2, help="record every k-th step")
    g.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="TERM=F1,F2,...",
        help="tune cost weights offline: factors on a term of J (goal, value, ...), grid over "
        "every --sweep given; scored on the replayed candidates (docs/world_model.md)",
    )
    g.add_argument("--image-size", type=positive_int, default=64)
    g.add_argument("--no-progress", action="store_true")
    add_checkpoint_options(g)
    gs = sub.add_parser(
        "goal-scale",
        help="fit a world model's latent units per m^2 of end-effector distance",
        description="Fits goal_scale (tactic.models.goal_scale) on held-out episodes; with "
        "--write, stores it in the checkpoint, so the hybrid planner weighs c_goal in the units "
        "of the kinematic position term.",
    )
    gs.add_argument("--world-model", required=True, help="world-model checkpoint")
    gs.add_argument("--data", required=True, help="the dataset it was trained on")
    gs.add_argument("--split", choices=["val", "train", "all"], default="val")
    gs.add_argument("--pairs", type=positive_int, default=200, help="frame pairs per episode")
    gs.add_argument("--write", action="store_true", help="store goal_scale in the checkpoint")
    args = p.parse_args(argv)
    if args.what == "kinematics":
        from tactic.bench.kinematics import bench_kinematics

        res = bench_kinematics(tuple(args.batch), args.device, args.dtype, args.repeats)
    elif args.what == "planner":
        from tactic.bench.planner import bench_latency, bench_peers

        if len(args.sizes) % 2:
            p.error("--sizes takes pairs N H")
        sizes = tuple(zip(args.sizes[::2], args.sizes[1::2], strict=True))
        res = {"tactic_k_step": bench_latency(sizes, args.repeats)}
        if not args.no_peers:
            peer_repeats = 15 if args.repeats is None else max(5, args.repeats // 2)
            res["peers"] = bench_peers(sizes, peer_repeats, args.steps, trials=args.trials)
    elif args.what == "controller":
        res = _controller(p, args)
    elif args.what == "world-model-gates":
        res = _gates(p, args)
    elif args.what == "goal-scale":
        res = _goal_scale(p, args)
    else:
        from tactic.bench.env import bench_env

        res = bench_env(args.steps, args.image_size, task=args.task)
    print(json.dumps({"benchmark": args.what, "machine": machine(), "results": res}, indent=2))
    return 0


def _controller_checkpoints(p: VerbParser, args) -> dict:
    """The checkpoint keywords of ``args.controller``; one-line errors for a wrong name, a
    missing file or an option the controller does not take."""
    from tactic.cli.options import CHECKPOINT_OPTIONS
    from tactic.eval.experiment import unused_checkpoints
    from tactic.planners.controller import CONTROLLERS

    if args.controller not in CONTROLLERS:
        p.error(f"unknown controller {args.controller!r}; known: {sorted(CONTROLLERS)}")
    try:
        kw = checkpoint_kwargs(args)
    except (OSError, ValueError) as e:
        p.error(str(e))
    unused = unused_checkpoints([args.controller], kw)
    if unused:
        p.error(f"{args.controller} takes no {', '.join(CHECKPOINT_OPTIONS[k][0] for k in unused)}")
    return kw


def _controller(p: VerbParser, args) -> dict:
    import dataclasses

    from tactic.bench.planner import bench_controller
    from tactic.bench.untrained import UNTRAINED
    from tactic.cli.options import CHECKPOINT_OPTIONS
    from tactic.eval.experiment import controller_checkpoints
    from tactic.planners.hybrid import HybridConfig

    kw = _controller_checkpoints(p, args)
    if args.all_full:  # a check before the first run, not a traceback after it
        from tactic.planners.controller import CONTROLLERS

        accepted = CONTROLLERS.entry(args.controller).accepted()
        if accepted is not None and "hybrid" not in accepted:
            p.error(f"--all-full times TACTIC's full model; {args.controller} has no two-fidelity "
                    "planner (no hybrid option)")  # fmt: skip
    run = {"task": args.task, "untrained": args.untrained, **kw}
    try:
        with checkpoint_dir(args.checkpoints):
            # "run": the controller as shipped (TACTIC: two-fidelity); "all_full": no draft
            res = {"run": bench_controller(args.controller, args.steps, **run)}
            if args.all_full:
                full = dataclasses.replace(HybridConfig(), two_fidelity=False)
                res["all_full"] = bench_controller(args.controller, args.steps, hybrid=full, **run)
    except FileNotFoundError as e:  # a checkpoint the controller needs: say what to pass
        takes = controller_checkpoints(args.controller, dict.fromkeys(CHECKPOINT_OPTIONS, ""))
        flags = " / ".join(CHECKPOINT_OPTIONS[k][0] + " FILE" for k in takes)
        hint = f"pass {flags} or --checkpoints DIR" if flags else "pass --checkpoints DIR"
        if args.controller in UNTRAINED and not args.untrained:
            hint += ", or --untrained to time its config's architecture untrained"
        p.error(f"{args.controller}: {e} ({hint})")
    except ValueError as e:  # --untrained with the checkpoint it replaces, or no such build
        if not args.untrained:
            raise
        p.error(str(e))
    return res


def _goal_scale(p: VerbParser, args) -> dict:
    import torch

    from tactic.models import WorldModel
    from tactic.models.goal_scale import calibrate
    from tactic.models.world_model import read_checkpoint

    try:
        model = WorldModel.load(args.world_model)
    except (OSError, ValueError) as e:
        p.error(str(e))
    res = calibrate(model, args.data, args.split, args.pairs)
    res["world_model"] = str(args.world_model)
    if args.write:
        ckpt = read_checkpoint(args.world_model)
        ckpt["hyper_parameters"]["goal_scale"] = res["alpha"]
        torch.save(ckpt, args.world_model)
        res["written"] = True
    return res


def _gates(p: VerbParser, args) -> dict:
    from tactic.bench.gates import bench_gates

    kw = _controller_checkpoints(p, args)
    sweep = {}
    for item in args.sweep:
        term, _, values = item.partition("=")
        try:
            sweep[term.strip()] = [float(v) for v in values.split(",")]
        except ValueError:
            p.error(f"--sweep takes TERM=F1,F2,... (numbers), got {item!r}")
        if not term.strip() or not sweep[term.strip()]:
            p.error(f"--sweep takes TERM=F1,F2,..., got {item!r}")
    if sweep and not args.candidates:
        p.error("--sweep scores replayed candidates: give --candidates > 0")
    with checkpoint_dir(args.checkpoints):
        return bench_gates(
            args.controller,
            task=args.task,
            seeds=args.seeds,
            states=args.states,
            candidates=args.candidates,
            every=args.every,
            image_size=args.image_size,
            progress=not args.no_progress,
            sweep=sweep or None,
            **kw,
        )
