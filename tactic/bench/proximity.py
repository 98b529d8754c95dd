"""Timing of the proximity mask on a ray-cast synthetic scene.

The scene: a camera with a 45 deg vertical field of view looks at a horizontal cylinder (an arm
link, radius 7.5 cm, 0.8 m away) resting against a sphere (the object, radius 17 cm) in front of a
wall at 1.2 m; about a fifth of the pixels are robot and a fifth object. 22 taxels sit on the
link's front surface, a few of them pressed above f_min.

Examples:
    >>> r = bench_proximity(32, 32, repeats=2)
    >>> sorted(r)[:3]
    ['height', 'mask_ms', 'n_active_taxels']
"""

from __future__ import annotations

import logging

import numpy as np

from tactic.bench.timing import median_ms
from tactic.envs.proximity import (
    intrinsics_from_fovy,
    proximity_mask,
    radius_for_resolution,
    taxel_indicator,
    visual_proximity,
)

__all__ = ["bench_proximity", "synthetic_scene"]

log = logging.getLogger(__name__)

ROBOT_ID = 1
OBJECT_ID = 2


def _first_hit(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest positive root t of ``a t^2 - 2 b t + c = 0`` per ray, inf where none. (P,) each."""
    disc = b * b - a * c
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(disc)
    t_near = (b - sq) / a
    t_far = (b + sq) / a
    t = np.where(t_near > 0, t_near, t_far)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def synthetic_scene(height: int = 64, width: int = 64, seed: int = 0) -> dict[str, np.ndarray]:
    """Ray-cast depth and segmentation of an arm link touching a sphere in front of a wall.

    Returns a dict with ``depth`` (H, W) float32 metres, ``segmentation`` (H, W) int64 (0 wall,
    1 robot, 2 object), ``K`` (3, 3), ``taxel_points`` (22, 3) camera-frame metres and ``forces``
    (22,) Newtons.
    """
    K = intrinsics_from_fovy(45.0, height, width)
    v, u = np.mgrid[0:height, 0:width]
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=-1).astype(np.float64)
    rays = pix @ np.linalg.inv(K).T  # (P, 3), with ray z = 1, so the hit parameter t is depth z

    # Link: cylinder along x with axis at (y, z) = (y0, z0), from x = -inf to x_end.
    y0, z0, r_link, x_end = -0.09, 0.8, 0.075, 0.18
    a = rays[:, 1] ** 2 + 1.0
    t_link = _first_hit(a, rays[:, 1] * y0 + z0, y0 * y0 + z0 * z0 - r_link**2)
    t_link = np.where(t_link * rays[:, 0] <= x_end, t_link, np.inf)

    # Object: sphere touching the underside of the link.
    centre, r_obj = np.array([0.04, 0.14, 0.86]), 0.17
    t_obj = _first_hit((rays**2).sum(-1), rays @ centre, centre @ centre - r_obj**2)

    t_wall = np.full(len(rays), 1.2)
    hits = np.stack([t_wall, t_link, t_obj])  # (3, P): background, robot, object
    seg = hits.argmin(axis=0)
    depth = hits.min(axis=0)

    rng = np.random.default_rng(seed)
    xs = np.linspace(-0.3, 0.15, 22)
    taxels = np.stack([xs, np.full(22, y0 + 0.5 * r_link), np.full(22, z0 - 0.8 * r_link)], -1)
    forces = np.where(rng.random(22) < 0.25, rng.uniform(3.0, 15.0, 22), rng.uniform(0.0, 1.5, 22))
    return {
        "depth": depth.reshape(height, width).astype(np.float32),
        "segmentation": seg.reshape(height, width).astype(np.int64),
        "K": K,
        "taxel_points": taxels,
        "forces": forces,
    }


def bench_proximity(height: int = 64, width: int = 64, repeats: int = 50) -> dict[str, float]:
    """Median wall time (ms) of the proximity mask and its two parts on :func:`synthetic_scene`.

    Returns a dict with the image size, the scene's robot/object pixel fractions and active
    taxel count, and ``mask_ms`` (full :func:`proximity_mask`), ``visual_ms``
    (:func:`visual_proximity`) and ``taxel_ms`` (:func:`taxel_indicator`).
    """
    s = synthetic_scene(height, width)
    depth, seg, K = s["depth"], s["segmentation"], s["K"]
    pts, forces = s["taxel_points"], s["forces"]
    r = radius_for_resolution(height)

    def full() -> np.ndarray:
        return proximity_mask(depth, seg, K, pts, forces)

    result = {
        "height": height,
        "width": width,
        "repeats": repeats,
        "robot_fraction": float((seg == ROBOT_ID).mean()),
        "object_fraction": float((seg == OBJECT_ID).mean()),
        "n_active_taxels": int((forces > 2.0).sum()),
        "radius_px": r,
        "mask_ms": median_ms(full, repeats, warmup=1)["median_ms"],
        "visual_ms": median_ms(lambda: visual_proximity(depth, seg, K), repeats, 0)["median_ms"],
        "taxel_ms": median_ms(
            lambda: taxel_indicator(depth.shape, pts, forces, K, 2.0, r), repeats, 0
        )["median_ms"],
    }
    return result


def main() -> None:
    """Log the timings at 64x64 and 128x128 (``python -m tactic.bench.proximity``)."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for size in (64, 128):
        r = bench_proximity(size, size)
        log.info(
            "%dx%d: mask %.3f ms (visual %.3f ms, taxels %.3f ms); robot %.0f%%, object %.0f%%, "
            "%d active taxels, r = %d px",
            size,
            size,
            r["mask_ms"],
            r["visual_ms"],
            r["taxel_ms"],
            100 * r["robot_fraction"],
            100 * r["object_fraction"],
            r["n_active_taxels"],
            r["radius_px"],
        )


if __name__ == "__main__":
    main()
