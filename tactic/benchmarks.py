"""Timing benchmarks behind ``tactic bench``; each returns a JSON-ready dict.

Figures are medians over repeats (milliseconds unless a key says otherwise), measured on
whatever machine runs them; ``machine()`` describes it.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable

import numpy as np
import torch


def machine() -> dict:
    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def median_ms(fn: Callable[[], object], repeats: int = 50, warmup: int = 5, sync=None) -> dict:
    """Median and 90th percentile wall time of ``fn()`` in ms."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        if sync:
            sync()
        t = time.perf_counter()
        fn()
        if sync:
            sync()
        times.append((time.perf_counter() - t) * 1e3)
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90))}


def bench_kinematics(
    batch: tuple[int, ...] = (100, 8),
    device: str = "cpu",
    dtype: str = "float32",
    repeats: int = 50,
) -> dict:
    """Batched kinematics of the Gen3: ours vs pytorch-kinematics' own FK/Jacobian."""
    import pytorch_kinematics as pk

    from tactic.robots import load_robot

    dt = getattr(torch, dtype)
    robot = load_robot("kinova3").to(device=device, dtype=dt)
    gen = torch.Generator().manual_seed(0)
    q = (torch.rand(*batch, 7, generator=gen) * 2 - 1).to(device, dt) * 2.0
    sync = torch.cuda.synchronize if str(device).startswith("cuda") else None
    out = {"batch": list(batch), "device": str(device), "dtype": dtype}
    out["taxel_jacobians_22"] = median_ms(lambda: robot.taxel_jacobians(q), repeats, sync=sync)
    out["taxel_kinematics_22"] = median_ms(lambda: robot.taxel_kinematics(q), repeats, sync=sync)
    out["link_frames"] = median_ms(lambda: robot.link_frames(q), repeats, sync=sync)
    out["ee_pose"] = median_ms(lambda: robot.ee_pose(q), repeats, sync=sync)
    out["ee_jacobian"] = median_ms(lambda: robot.ee_jacobian(q), repeats, sync=sync)
    flat = q.reshape(-1, 7)
    chain = robot.chain.to(device=device, dtype=dt)
    serial = pk.SerialChain(robot.chain.to(dtype=torch.float32), robot.ee_link).to(
        device=device, dtype=dt
    )
    out["pk_forward_kinematics_all_frames"] = median_ms(
        lambda: chain.forward_kinematics(flat), repeats, sync=sync
    )
    out["pk_ee_jacobian"] = median_ms(lambda: serial.jacobian(flat), repeats, sync=sync)
    return out


def bench_env(steps: int = 100, image_size: int = 64, seed: int = 0) -> dict:
    """Maze control-step time without images and with RGB-D + segmentation + proximity."""
    from tactic import keys
    from tactic.envs import make

    out = {"control_hz": 40, "image_size": image_size}
    for label, images in (("no_images", False), ("images", True)):
        env = make("maze", seed=seed, images=images, image_size=image_size)
        td = env.reset()
        rng = np.random.default_rng(seed)
        times = []
        for _ in range(steps):
            td.set(keys.ACTION, torch.as_tensor(rng.uniform(-0.5, 0.5, 7), dtype=torch.float32))
            t = time.perf_counter()
            td = env.step(td)["next"]
            times.append((time.perf_counter() - t) * 1e3)
            if td.get(keys.DONE).item():
                td = env.reset()
        out[label] = {
            "step_median_ms": float(np.median(times)),
            "step_p90_ms": float(np.percentile(times, 90)),
            "steps_per_s": float(1e3 / np.median(times)),
        }
        if images:
            cam = env.camera
            out[label]["render_median_ms"] = median_ms(lambda c=cam, e=env: c.render(e.data), 30)[
                "median_ms"
            ]
        env.close()
    from tactic.envs.bench_proximity import bench_proximity

    out["proximity_mask_synthetic"] = bench_proximity(image_size, image_size, repeats=50)
    return out
