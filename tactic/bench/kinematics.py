"""``tactic bench kinematics``: batched FK and taxel Jacobians, ours vs pytorch-kinematics."""

from __future__ import annotations

import torch

from tactic.bench.timing import device_sync, median_ms


def bench_kinematics(
    batch: tuple[int, ...] = (100, 8),
    device: str = "cpu",
    dtype: str = "float32",
    repeats: int = 50,
    robot: str | None = None,
) -> dict:
    """Median / p90 ms of the robot's batched kinematics on ``batch`` random configurations.

    Args:
        batch: leading dimensions of the joint batch, e.g. (N, H) = (100, 8).
        device: torch device of the robot and the batch.
        dtype: ``float32`` or ``float64``.
        repeats: timed calls per figure.
        robot: registered robot name (default: the package's default robot).
    """
    import pytorch_kinematics as pk

    from tactic.robots import load_robot

    dt = getattr(torch, dtype)
    rb = (load_robot() if robot is None else load_robot(robot)).to(device=device, dtype=dt)
    gen = torch.Generator().manual_seed(0)
    q = (torch.rand(*batch, rb.n_dof, generator=gen) * 2 - 1).to(device, dt) * 2.0  # (*batch, n)
    sync = device_sync(device)
    out = {"batch": list(batch), "device": str(device), "dtype": dtype}
    n_s = rb.n_taxels
    # the key names the taxel count (22 on the Gen3 skin), as in earlier stored results
    out[f"taxel_jacobians_{n_s}"] = median_ms(lambda: rb.taxel_jacobians(q), repeats, sync=sync)
    out[f"taxel_kinematics_{n_s}"] = median_ms(lambda: rb.taxel_kinematics(q), repeats, sync=sync)
    out["link_frames"] = median_ms(lambda: rb.link_frames(q), repeats, sync=sync)
    out["ee_pose"] = median_ms(lambda: rb.ee_pose(q), repeats, sync=sync)
    out["ee_jacobian"] = median_ms(lambda: rb.ee_jacobian(q), repeats, sync=sync)
    flat = q.reshape(-1, rb.n_dof)
    chain = rb.chain.to(device=device, dtype=dt)
    serial = pk.SerialChain(rb.chain.to(dtype=torch.float32), rb.ee_link).to(
        device=device, dtype=dt
    )
    out["pk_forward_kinematics_all_frames"] = median_ms(
        lambda: chain.forward_kinematics(flat), repeats, sync=sync
    )
    out["pk_ee_jacobian"] = median_ms(lambda: serial.jacobian(flat), repeats, sync=sync)
    return out
