"""``tactic bench env``: control-step time of a task environment, with and without images."""

from __future__ import annotations

import numpy as np
import torch

from tactic.bench.timing import median_ms


def bench_env(steps: int = 100, image_size: int = 64, seed: int = 0, task: str = "maze") -> dict:
    """Median / p90 ms of one control step without images and with RGB-D + segmentation +
    proximity mask, the camera's render time, and the synthetic proximity-mask benchmark.

    Random joint-velocity commands in [-0.5, 0.5] rad/s; an episode that ends is reset
    (untimed).
    """
    from tactic import keys
    from tactic.bench.proximity import bench_proximity
    from tactic.envs import make

    out: dict = {}
    for label, images in (("no_images", False), ("images", True)):
        env = make(task, seed=seed, images=images, image_size=image_size)
        spec = env.task
        if not out:
            out.update(control_hz=round(spec.control_hz), image_size=image_size)
        n_dof = spec.n_dof
        state = {"td": env.reset()}
        rng = np.random.default_rng(seed)

        def command(st=state, rng=rng, n=n_dof) -> None:
            a = torch.as_tensor(rng.uniform(-0.5, 0.5, n), dtype=torch.float32)  # (n,) rad/s
            st["td"].set(keys.ACTION, a)

        def step(st=state, e=env) -> None:
            st["td"] = e.step(st["td"])["next"]

        def restart(_, st=state, e=env) -> None:
            if st["td"].get(keys.DONE).item():
                st["td"] = e.reset()

        t = median_ms(step, steps, warmup=0, setup=command, after=restart)
        out[label] = {
            "step_median_ms": t["median_ms"],
            "step_p90_ms": t["p90_ms"],
            "steps_per_s": float(1e3 / t["median_ms"]),
        }
        if images:
            cam = env.camera
            out[label]["render_median_ms"] = median_ms(lambda c=cam, e=env: c.render(e.data), 30)[
                "median_ms"
            ]
        env.close()
    out["proximity_mask_synthetic"] = bench_proximity(image_size, image_size, repeats=50)
    return out
