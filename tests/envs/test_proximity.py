"""Proximity mask on synthetic scenes whose answers are known analytically or by brute force."""

from __future__ import annotations

import dataclasses
import doctest
import math
import sys

import numpy as np
import pytest

from tactic.bench import proximity as bench
from tactic.envs import proximity as prox
from tactic.envs.arm import ArmConfig
from tactic.envs.proximity import (
    GroundTruthSegmenter,
    ProximityConfig,
    Segmenter,
    YoloSegmenter,
    intrinsics_from_fovy,
    project,
    proximity_mask,
    radius_for_resolution,
    taxel_indicator,
    unproject,
    visual_proximity,
)

ROBOT, OBJECT = 1, 2


def random_K(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    fx, fy = rng.uniform(30, 80, size=2)
    cx, cy = rng.uniform(0.3, 0.7) * width, rng.uniform(0.3, 0.7) * height
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def brute_force_field(depth, seg, K, d_max):
    """All-pairs reference for M_vis: (H, W) float64."""
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W]
    pts = np.stack([u, v, np.ones_like(u)], -1).astype(float) @ np.linalg.inv(K).T
    pts *= depth[..., None]
    ok = np.isfinite(depth) & (depth > 0)
    robot, obj = pts[(seg == ROBOT) & ok], pts[(seg == OBJECT) & ok]
    out = np.zeros((H, W))
    if len(robot) and len(obj):
        d = np.linalg.norm(robot[:, None, :] - obj[None, :, :], axis=-1).min(axis=1)
        out[(seg == ROBOT) & ok] = np.clip(1 - d / d_max, 0, 1)
    return out


# ---------------------------------------------------------------------------------------------
# camera geometry


def test_intrinsics_from_fovy_matches_frustum():
    H, W, fovy = 48, 64, 60.0
    K = intrinsics_from_fovy(fovy, H, W)
    f = 0.5 * H / math.tan(math.radians(fovy) / 2)
    np.testing.assert_allclose(K, [[f, 0, 31.5], [0, f, 23.5], [0, 0, 1]])
    z = 2.0
    top_edge = [0.0, -z * math.tan(math.radians(fovy) / 2), z]  # upper frustum plane
    on_axis = [0.0, 0.0, z]
    uv, valid = project(np.array([top_edge, on_axis]), K)
    assert valid.all()
    np.testing.assert_allclose(uv[0], [(W - 1) / 2, -0.5], atol=1e-9)  # outer edge of row 0
    np.testing.assert_allclose(uv[1], [(W - 1) / 2, (H - 1) / 2], atol=1e-9)
    # square pixels: the horizontal field of view follows from the aspect ratio
    fovx = 2 * math.degrees(math.atan(0.5 * W / K[0, 0]))
    assert fovx == pytest.approx(
        2 * math.degrees(math.atan(W / H * math.tan(math.radians(fovy) / 2)))
    )
    with pytest.raises(ValueError):
        intrinsics_from_fovy(180.0, H, W)


def test_unproject_project_round_trip():
    rng = np.random.default_rng(0)
    H, W = 20, 30
    K = random_K(rng, H, W)
    depth = rng.uniform(0.2, 3.0, size=(H, W))
    pts = unproject(depth, K)
    assert pts.shape == (H * W, 3)
    uv, valid = project(pts, K)
    assert valid.all()
    v, u = np.mgrid[0:H, 0:W]
    np.testing.assert_allclose(uv, np.stack([u.ravel(), v.ravel()], -1), atol=1e-9)
    np.testing.assert_allclose(pts[:, 2], depth.ravel())
    # and the other way: random points in front of the camera
    p = rng.uniform([-1, -1, 0.5], [1, 1, 3], size=(100, 3))
    uv, valid = project(p, K)
    np.testing.assert_allclose((uv - K[:2, 2]) * p[:, 2:] / K[[0, 1], [0, 1]], p[:, :2])


def test_unproject_fronto_parallel_plane():
    H, W, z0 = 16, 24, 0.75
    K = intrinsics_from_fovy(50.0, H, W)
    pts = unproject(np.full((H, W), z0), K)
    v, u = np.mgrid[0:H, 0:W]
    f = K[0, 0]
    np.testing.assert_allclose(pts[:, 2], z0)
    np.testing.assert_allclose(pts[:, 0], (u.ravel() - (W - 1) / 2) * z0 / f)
    np.testing.assert_allclose(pts[:, 1], (v.ravel() - (H - 1) / 2) * z0 / f)


def test_unproject_skips_invalid_depth_and_respects_mask():
    K = intrinsics_from_fovy(60.0, 4, 4)
    depth = np.ones((4, 4))
    depth[0, 0], depth[0, 1], depth[0, 2], depth[0, 3] = 0.0, -1.0, np.nan, np.inf
    assert unproject(depth, K).shape == (12, 3)
    mask = np.zeros((4, 4), bool)
    mask[0, :2] = mask[3, 3] = True
    pts = unproject(depth, K, mask)
    assert pts.shape == (1, 3)
    np.testing.assert_allclose(project(pts, K)[0], [[3.0, 3.0]])


def test_project_flags_points_behind_camera():
    K = intrinsics_from_fovy(60.0, 10, 10)
    uv, valid = project(np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, 0.0], [np.nan, 0, 1]]), K)
    assert valid.tolist() == [True, False, False, False]
    assert np.isnan(uv[1:]).all()


# ---------------------------------------------------------------------------------------------
# visual proximity field


def lateral_patches(z=0.5, gap_px=4, H=12, W=40, fovy=10.0):
    """Robot patch (columns < c0) and object patch (columns >= c0 + gap_px) on one plane."""
    K = intrinsics_from_fovy(fovy, H, W)
    depth = np.full((H, W), z)
    seg = np.zeros((H, W), np.int64)
    c0 = 15
    seg[2:10, :c0] = ROBOT
    seg[2:10, c0 + gap_px :] = OBJECT
    return depth, seg, K, c0 + gap_px


def test_lateral_gap_distance_is_analytic():
    z, d_max = 0.5, 0.05
    depth, seg, K, first_obj_col = lateral_patches(z)
    m = visual_proximity(depth, seg, K, d_max=d_max)
    # Same rows, same depth: the nearest object point is in the same row at the first object
    # column, at lateral distance (first_obj_col - u) * z / f.
    rows, cols = np.nonzero(seg == ROBOT)
    d = (first_obj_col - cols) * z / K[0, 0]
    np.testing.assert_allclose(m[rows, cols], np.clip(1 - d / d_max, 0, 1), atol=1e-6)
    assert (m[rows, cols] > 0).any() and (m[rows, cols] == 0).any()  # both regimes present


def scene_plane_and_sphere(H=24, W=32, seed=0):
    """Tilted robot plane at the top, a sphere object below, background elsewhere."""
    rng = np.random.default_rng(seed)
    K = intrinsics_from_fovy(20.0, H, W)
    v, u = np.mgrid[0:H, 0:W]
    rays = np.stack([u, v, np.ones_like(u)], -1).astype(float) @ np.linalg.inv(K).T
    depth = 0.6 + 0.002 * u + rng.normal(0, 1e-3, (H, W))  # tilted, noisy robot plane
    seg = np.where(v < H // 2, ROBOT, 0)
    c, r = np.array([0.01, 0.035, 0.62]), 0.05
    b, cc = rays @ c, c @ c - r * r
    a = (rays**2).sum(-1)
    disc = b * b - a * cc
    t = (b - np.sqrt(np.where(disc > 0, disc, 0))) / a
    hit = (disc > 0) & (t < depth)
    depth = np.where(hit, t, depth)
    seg = np.where(hit, OBJECT, seg)
    return depth.astype(np.float32), seg, K


@pytest.mark.parametrize("d_max", [0.03, 0.05, 0.1])
def test_visual_field_matches_brute_force(d_max):
    depth, seg, K = scene_plane_and_sphere()
    assert (seg == ROBOT).any() and (seg == OBJECT).any()
    m = visual_proximity(depth, seg, K, d_max=d_max)
    assert m.dtype == np.float32 and m.shape == depth.shape
    assert (m > 0).any() and (m[seg == ROBOT] == 0).any()
    np.testing.assert_allclose(m, brute_force_field(depth.astype(float), seg, K, d_max), atol=1e-5)


def test_visual_field_on_bench_scene_matches_brute_force():
    s = bench.synthetic_scene(40, 40)
    m = visual_proximity(s["depth"], s["segmentation"], s["K"])
    ref = brute_force_field(s["depth"].astype(float), s["segmentation"], s["K"], 0.05)
    assert ref.max() > 0.5  # the link touches the sphere
    np.testing.assert_allclose(m, ref, atol=1e-5)


def test_visual_field_zero_outside_robot_and_in_range():
    depth, seg, K = scene_plane_and_sphere()
    m = visual_proximity(depth, seg, K, d_max=0.1)
    assert (m[seg != ROBOT] == 0).all()
    assert m.min() >= 0 and m.max() <= 1 and m.max() > 0


def test_visual_field_zero_without_object_or_robot():
    depth, seg, K = scene_plane_and_sphere()
    no_obj = np.where(seg == OBJECT, 0, seg)
    no_robot = np.where(seg == ROBOT, 0, seg)
    assert not visual_proximity(depth, no_obj, K).any()
    assert not visual_proximity(depth, no_robot, K).any()
    # object pixels without valid depth do not count as object points
    assert not visual_proximity(np.where(seg == OBJECT, 0.0, depth), seg, K).any()


def test_visual_field_far_is_zero_and_invalid_robot_depth_is_zero():
    depth, seg, K, _ = lateral_patches(z=0.5, gap_px=30, W=60)  # gap ~ 0.29 m >> d_max
    assert not visual_proximity(depth, seg, K, d_max=0.05).any()
    depth, seg, K, _ = lateral_patches(z=0.5, gap_px=1)
    depth[seg == ROBOT] = np.nan
    assert not visual_proximity(depth, seg, K).any()


def test_visual_field_custom_ids():
    depth, seg, K = scene_plane_and_sphere()
    relabel = np.select([seg == ROBOT, seg == OBJECT], [7, 3], 0)
    np.testing.assert_array_equal(
        visual_proximity(depth, relabel, K, robot_id=7, object_id=3),
        visual_proximity(depth, seg, K),
    )


# ---------------------------------------------------------------------------------------------
# taxel indicator


def test_taxel_disk_position_and_area():
    H, W, r = 64, 64, 5
    K = intrinsics_from_fovy(60.0, H, W)
    u0, v0, z = 20.0, 40.0, 0.8
    p = np.array([[(u0 - K[0, 2]) * z / K[0, 0], (v0 - K[1, 2]) * z / K[1, 1], z]])
    img = taxel_indicator((H, W), p, np.array([3.0]), K, f_min=2.0, radius_px=r)
    assert img.dtype == np.float32 and set(np.unique(img)) == {0.0, 1.0}
    rows, cols = np.nonzero(img)
    assert img[int(v0), int(u0)] == 1
    np.testing.assert_allclose([cols.mean(), rows.mean()], [u0, v0], atol=1e-9)  # symmetric
    assert np.hypot(cols - u0, rows - v0).max() <= r
    # lattice points in a radius-5 disk (Gauss circle problem): 81, vs pi r^2 = 78.5
    assert img.sum() == 81
    assert img.sum() == pytest.approx(math.pi * r * r, rel=0.05)


def test_taxel_disk_subpixel_centre_area():
    H, W, r = 64, 64, 8
    K = intrinsics_from_fovy(60.0, H, W)
    rng = np.random.default_rng(1)
    uv = rng.uniform(15, 45, size=(20, 2))
    for u0, v0 in uv:
        p = np.array([[(u0 - K[0, 2]) / K[0, 0], (v0 - K[1, 2]) / K[1, 1], 1.0]])
        img = taxel_indicator((H, W), p, [5.0], K, radius_px=r)
        assert img.sum() == pytest.approx(math.pi * r * r, rel=0.08)
        rows, cols = np.nonzero(img)
        assert np.hypot(cols - u0, rows - v0).max() <= r


def test_taxel_threshold_behind_camera_and_outside():
    H, W = 32, 32
    K = intrinsics_from_fovy(60.0, H, W)
    centre = np.array([0.0, 0.0, 1.0])
    shape = (H, W)
    assert not taxel_indicator(shape, [centre], [1.0], K).any()  # below f_min
    assert not taxel_indicator(shape, [centre], [2.0], K).any()  # "exceeding" is strict
    assert taxel_indicator(shape, [centre], [2.01], K).any()
    # behind the camera: -p would project onto the same pixel without the z > 0 check
    assert not taxel_indicator(shape, [-centre], [10.0], K).any()
    far = np.array([50.0, 0.0, 1.0])  # far outside the image
    assert not taxel_indicator(shape, [far], [10.0], K).any()
    # a disk centred just outside the right border is cropped, not dropped
    edge = np.array([(W + 1.5 - K[0, 2]) / K[0, 0], 0.0, 1.0])
    img = taxel_indicator(shape, [edge], [10.0], K, radius_px=4)
    assert img.any()
    assert set(np.nonzero(img)[1]) == {W - 2, W - 1}  # |u - (W + 1.5)| <= 4
    assert not taxel_indicator(shape, np.zeros((0, 3)), np.zeros(0), K).any()


def test_taxel_many_disks_union():
    H, W = 40, 40
    K = intrinsics_from_fovy(60.0, H, W)
    centres = [(8.0, 8.0), (30.0, 10.0), (20.0, 30.0)]
    pts = np.array([[(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0] for u, v in centres])
    forces = np.array([5.0, 1.0, 5.0])
    img = taxel_indicator((H, W), pts, forces, K, radius_px=3)
    v, u = np.mgrid[0:H, 0:W]
    ref = np.zeros((H, W), bool)
    for (uc, vc), f in zip(centres, forces, strict=True):
        if f > 2.0:
            ref |= (u - uc) ** 2 + (v - vc) ** 2 <= 9
    np.testing.assert_array_equal(img.astype(bool), ref)


# ---------------------------------------------------------------------------------------------
# fused mask


def test_proximity_mask_is_per_pixel_max():
    depth, seg, K = scene_plane_and_sphere()
    H, W = depth.shape
    pts = unproject(depth, K, seg == ROBOT)[::25]  # taxels on the robot surface
    forces = np.linspace(0, 6, len(pts))
    m = proximity_mask(depth, seg, K, pts, forces, d_max=0.1, f_min=2.0, radius_px=1)
    m_vis = visual_proximity(depth, seg, K, d_max=0.1)
    m_tax = taxel_indicator((H, W), pts, forces, K, f_min=2.0, radius_px=1)
    assert m_vis.any() and m_tax.any() and (m_tax > m_vis).any() and (m_vis > m_tax).any()
    np.testing.assert_array_equal(m, np.maximum(m_vis, m_tax))
    assert m.dtype == np.float32 and m.min() >= 0 and m.max() <= 1


def test_proximity_mask_default_radius_scales_with_height():
    for H in (64, 224):
        K = intrinsics_from_fovy(45.0, H, H)
        depth, seg = np.ones((H, H)), np.zeros((H, H), np.int64)
        p = np.array([[0.0, 0.0, 1.0]])
        m = proximity_mask(depth, seg, K, p, np.array([5.0]))
        ref = taxel_indicator((H, H), p, [5.0], K, radius_px=radius_for_resolution(H))
        np.testing.assert_array_equal(m, ref)


def test_radius_for_resolution():
    assert radius_for_resolution(224) == 5
    assert radius_for_resolution(64) == 1
    assert radius_for_resolution(128) == 3
    assert radius_for_resolution(448) == 10
    assert radius_for_resolution(8) == 1
    assert radius_for_resolution(64, base_radius=5, base_height=64) == 5


def test_config_defaults_are_paper_values_and_feed_the_mask():
    cfg = ProximityConfig()
    f_min = ArmConfig().f_min  # the mask's taxel threshold is the task's f_min
    assert (cfg.d_max, f_min, cfg.radius_px) == (0.05, 2.0, None)
    depth, seg, K = scene_plane_and_sphere()
    pts, forces = np.zeros((22, 3)) + [0, 0, 0.6], np.full(22, 3.0)
    np.testing.assert_array_equal(
        proximity_mask(depth, seg, K, pts, forces, f_min=f_min, **dataclasses.asdict(cfg)),
        proximity_mask(depth, seg, K, pts, forces),
    )


# ---------------------------------------------------------------------------------------------
# segmenters


def test_ground_truth_segmenter():
    rgb = np.zeros((5, 6, 3), np.uint8)
    seg = np.arange(30).reshape(5, 6) % 3
    s = GroundTruthSegmenter()
    assert isinstance(s, Segmenter)
    np.testing.assert_array_equal(s(rgb, segmentation=seg), seg)
    with pytest.raises(KeyError, match="segmentation="):
        s(rgb)
    with pytest.raises(ValueError):
        s(rgb, segmentation=seg.T)


def test_yolo_segmenter_missing_ultralytics(monkeypatch):
    monkeypatch.setitem(sys.modules, "ultralytics", None)  # makes `import ultralytics` fail
    with pytest.raises(ImportError, match="pip install ultralytics"):
        YoloSegmenter("weights.pt", {"robot": 1, "maze": 2})


# ---------------------------------------------------------------------------------------------
# docs and benchmark


@pytest.mark.parametrize("module", [prox, bench])
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_bench_scene_is_realistic():
    s = bench.synthetic_scene(64, 64)
    seg = s["segmentation"]
    assert 0.1 < (seg == ROBOT).mean() < 0.3 and 0.1 < (seg == OBJECT).mean() < 0.3
    assert s["taxel_points"].shape == (22, 3) and s["forces"].shape == (22,)
    r = bench.bench_proximity(16, 16, repeats=1)
    assert r["mask_ms"] > 0 and r["visual_ms"] > 0 and r["taxel_ms"] > 0
