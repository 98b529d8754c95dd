"""Proximity mask M_t: an image-aligned map of where the arm is near or touching the object.

Paper, Sec. "Building a Contact-Centric Representation" and Appendix B1. Given an aligned depth
image, a segmentation into robot (Omega_r) and object (Omega_o) pixels, the camera intrinsics K,
and the taxel forces with the taxel centres in the camera frame:

1. unproject robot and object pixels to 3-D point sets P_r, P_h: ``p = z K^-1 [u, v, 1]^T``;
2. for each robot point, its distance to the nearest object point, d(p), from a kd-tree on P_h;
3. visual field ``M_vis = clip(1 - d / d_max, 0, 1)`` on robot pixels, zero elsewhere;
4. taxel indicator: a filled unit disk of radius r px at the projection of every taxel whose force
   exceeds f_min;
5. ``M = clip(max(M_vis, M_tax), 0, 1)``.

Conventions used throughout:

* Camera frame as in OpenCV: x right, y down, z forward (along the optical axis), metres.
  (MuJoCo cameras look along -z with y up; flip the y and z axes to get this frame.)
* Pixel (u, v): u is the column index (along the width), v the row index; pixel *centres* sit at
  integer coordinates, so the image spans ``u in [-0.5, W - 0.5]``, ``v in [-0.5, H - 0.5]``.
* Depth is the z coordinate (distance along the optical axis, not along the ray), metres; a depth
  that is not finite or <= 0 marks a pixel without a measurement.
* Images in and out are numpy arrays; masks are float32. Geometry (K, points, pixel coordinates)
  is float64, which is what the kd-tree works in anyway.

The mask code only sees an integer segmentation image, so it does not depend on where that came
from: the simulator's ground truth (:class:`GroundTruthSegmenter`) or a trained YOLO11-seg model
(:class:`YoloSegmenter`, as on the real robot).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "GroundTruthSegmenter",
    "ProximityConfig",
    "Segmenter",
    "YoloSegmenter",
    "intrinsics_from_fovy",
    "project",
    "proximity_mask",
    "radius_for_resolution",
    "taxel_indicator",
    "unproject",
    "visual_proximity",
]

# Reference image height for the paper's r = 5 px (see radius_for_resolution).
RADIUS_REFERENCE_HEIGHT = 224


@dataclass
class ProximityConfig:
    """Hyper-parameters of the proximity mask (paper, Appendix B1).

    The taxel threshold f_min is the task's (``ArmConfig.f_min``), shared with the planner.
    """

    d_max: float = 0.05  # d_max, metres: distance at which the visual proximity field reaches 0
    radius_px: int | None = None  # r, taxel disk radius in px; None: radius_for_resolution(H)


# ----------------------------------------------------------------------------------------------
# camera geometry


def intrinsics_from_fovy(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Pinhole intrinsics K (3, 3), float64, of a camera with square pixels.

    MuJoCo convention: ``fovy_deg`` is the full vertical field of view in degrees, measured between
    the outer edges of the first and last pixel rows, so ``f = (H / 2) / tan(fovy / 2)`` pixels for
    both axes. With pixel centres at integer coordinates the principal point (image centre) is
    ``((W - 1) / 2, (H - 1) / 2)``; :func:`project` and :func:`unproject` use the same convention,
    so a point on the optical axis lands on the image centre and a point on the upper edge of the
    frustum lands on ``v = -0.5``.

    Args:
        fovy_deg: vertical field of view, degrees, in (0, 180).
        height, width: image size in pixels.

    Returns:
        K = [[f, 0, cx], [0, f, cy], [0, 0, 1]].

    Examples:
        >>> K = intrinsics_from_fovy(90.0, 64, 64)
        >>> round(float(K[0, 0]), 6), float(K[0, 2]), float(K[1, 2])
        (32.0, 31.5, 31.5)
    """
    if not 0.0 < fovy_deg < 180.0:
        raise ValueError(f"fovy_deg must be in (0, 180), got {fovy_deg}")
    if height <= 0 or width <= 0:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array(
        [[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]],
        dtype=np.float64,
    )


def _valid_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels with a usable depth (finite and > 0)."""
    return np.isfinite(depth) & (depth > 0)


def _unproject_pixels(
    depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Points (P, 3) of the selected valid pixels and their (rows, cols) indices, each (P,)."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    sel = _valid_depth(depth)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != depth.shape:
            raise ValueError(f"mask shape {mask.shape} != depth shape {depth.shape}")
        sel &= mask
    rows, cols = np.nonzero(sel)
    z = depth[rows, cols].astype(np.float64)
    pix = np.stack([cols, rows, np.ones_like(rows)], axis=-1).astype(np.float64)  # (P, 3)
    rays = pix @ np.linalg.inv(np.asarray(K, dtype=np.float64)).T  # (P, 3), K^-1 [u, v, 1]
    return rays * z[:, None], (rows, cols)


def unproject(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Back-project pixels to camera-frame points: ``p(u, v) = z(u, v) K^-1 [u, v, 1]^T``.

    Args:
        depth: (H, W) depth along the optical axis, metres; non-finite or <= 0 means no reading.
        K: (3, 3) intrinsics.
        mask: optional (H, W) bool, the pixels to unproject (default: all).

    Returns:
        points (P, 3) float64, metres, camera frame (x right, y down, z forward), one per selected
        pixel with valid depth, in row-major pixel order (as ``np.nonzero``).
    """
    return _unproject_pixels(depth, K, mask)[0]


def project(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points to pixel coordinates: ``[u, v, 1]^T ~ K p``.

    Args:
        points_cam: (P, 3) points in the camera frame, metres.
        K: (3, 3) intrinsics.

    Returns:
        uv: (P, 2) float64 pixel coordinates (u = column, v = row; pixel centres at integers),
            NaN where invalid.
        valid: (P,) bool, True for finite points in front of the camera (z > 0). Points outside
            the image but in front of the camera are valid; callers crop.
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    valid = np.isfinite(p).all(axis=-1) & (p[:, 2] > 0)
    uv = np.full((p.shape[0], 2), np.nan)
    q = p[valid] @ np.asarray(K, dtype=np.float64).T  # (P', 3)
    uv[valid] = q[:, :2] / q[:, 2:3]
    return uv, valid


# ----------------------------------------------------------------------------------------------
# proximity mask


def visual_proximity(
    depth: np.ndarray,
    segmentation: np.ndarray,
    K: np.ndarray,
    d_max: float = 0.05,
    robot_id: int = 1,
    object_id: int = 2,
) -> np.ndarray:
    """Visual proximity field ``M_vis(u, v) = clip(1 - d(p(u, v)) / d_max, 0, 1)`` on robot pixels.

    ``d(p)`` is the Euclidean distance (metres) from the robot pixel's 3-D point to the nearest
    unprojected object point. Pixels outside the robot mask, robot pixels without valid depth, and
    every pixel when the image has no robot or no (valid-depth) object pixels are 0.

    Args:
        depth: (H, W) depth along the optical axis, metres.
        segmentation: (H, W) integer class ids.
        K: (3, 3) intrinsics.
        d_max: metres, the distance at which the field reaches 0 (paper: 0.05 m).
        robot_id, object_id: class ids of robot and object pixels.

    Returns:
        (H, W) float32 in [0, 1].
    """
    depth = np.asarray(depth)
    segmentation = np.asarray(segmentation)
    if segmentation.shape != depth.shape:
        raise ValueError(f"segmentation shape {segmentation.shape} != depth shape {depth.shape}")
    if d_max <= 0:
        raise ValueError(f"d_max must be positive, got {d_max}")
    out = np.zeros(depth.shape, dtype=np.float32)
    robot_pts, (rows, cols) = _unproject_pixels(depth, K, segmentation == robot_id)
    object_pts, _ = _unproject_pixels(depth, K, segmentation == object_id)
    if len(robot_pts) == 0 or len(object_pts) == 0:
        return out
    # Sliding-midpoint splits without node compaction build and query faster on these few
    # thousand points (the result is the same exact nearest neighbour). Beyond d_max the field
    # is 0 anyway, so the search is bounded: unmatched queries return inf.
    tree = cKDTree(object_pts, balanced_tree=False, compact_nodes=False)
    dist, _ = tree.query(robot_pts, k=1, distance_upper_bound=d_max)
    out[rows, cols] = np.clip(1.0 - dist / d_max, 0.0, 1.0)
    return out


def taxel_indicator(
    shape: tuple[int, int],
    taxel_points_cam: np.ndarray,
    forces: np.ndarray,
    K: np.ndarray,
    f_min: float = 2.0,
    radius_px: float = 5,
) -> np.ndarray:
    """Binary taxel image M_tax: filled unit disks at the projections of the active taxels.

    A taxel is active when its force is strictly greater than ``f_min``. Its disk is the set of
    pixels whose centre lies within ``radius_px`` of the (sub-pixel) projected taxel centre, so a
    disk centred on a pixel covers the lattice points of a circle of radius r (about pi r^2).
    Taxels behind the camera (z <= 0) are skipped; disks are cropped at the image border, and a
    taxel whose disk misses the image draws nothing.

    Args:
        shape: (H, W) of the output image.
        taxel_points_cam: (N, 3) taxel centres in the camera frame, metres (N = 22 for the skin).
        forces: (N,) taxel normal forces, Newtons.
        K: (3, 3) intrinsics.
        f_min: Newtons, activation threshold (paper: 2 N).
        radius_px: disk radius r in pixels (paper: 5 px; see :func:`radius_for_resolution`).

    Returns:
        (H, W) float32 with values in {0, 1}.
    """
    height, width = int(shape[0]), int(shape[1])
    out = np.zeros((height, width), dtype=np.float32)
    pts = np.asarray(taxel_points_cam, dtype=np.float64).reshape(-1, 3)
    forces = np.asarray(forces, dtype=np.float64).reshape(-1)
    if len(forces) != len(pts):
        raise ValueError(f"{len(pts)} taxel points but {len(forces)} forces")
    if radius_px < 0:
        raise ValueError(f"radius_px must be >= 0, got {radius_px}")
    active = forces > f_min
    if not active.any():
        return out
    uv, valid = project(pts[active], K)
    uv = uv[valid]
    r = float(radius_px)
    # Keep taxels whose disk can touch the image; also keeps the integer conversion below bounded.
    near = (
        (uv[:, 0] >= -0.5 - r)
        & (uv[:, 0] <= width - 0.5 + r)
        & (uv[:, 1] >= -0.5 - r)
        & (uv[:, 1] <= height - 0.5 + r)
    )
    uv = uv[near]
    if len(uv) == 0:
        return out
    # One (2R+1)^2 stencil around each taxel's nearest pixel, tested against the exact centre:
    # O(N r^2) work, independent of the image size.
    reach = int(math.ceil(r)) + 1
    offsets = np.arange(-reach, reach + 1)
    base = np.rint(uv).astype(np.int64)  # (N, 2) nearest pixel
    cols = base[:, 0, None, None] + offsets[None, None, :]  # (N, 1, S)
    rows = base[:, 1, None, None] + offsets[None, :, None]  # (N, S, 1)
    inside = (cols - uv[:, 0, None, None]) ** 2 + (rows - uv[:, 1, None, None]) ** 2 <= r * r
    inside &= (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)  # (N, S, S)
    rows, cols = np.broadcast_arrays(rows, cols)
    out[rows[inside], cols[inside]] = 1.0
    return out


def radius_for_resolution(
    height: int, base_radius: float = 5, base_height: int = RADIUS_REFERENCE_HEIGHT
) -> int:
    """Taxel disk radius r in pixels for an image ``height`` pixels tall.

    The paper uses r = 5 px but does not state the image size it was drawn at. We reference it to
    a 224-pixel-tall image, the input resolution of the DINOv3 encoder that consumes M_t, and scale
    r linearly with the image height so the disk covers the same fraction of the field of view:
    ``r = max(1, round_half_up(base_radius * height / base_height))``. This gives r = 1 px at 64,
    3 px at 128, 5 px at 224, 6 px at 256, and 11 px at 480 rows. (At 224 px and a RealSense-like
    42 deg vertical field of view, 5 px is about 1.7 cm at 1 m: the size of a taxel.)

    Args:
        height: image height, pixels.
        base_radius: r at the reference height, pixels (paper: 5).
        base_height: reference image height, pixels.

    Returns:
        r, an integer >= 1.
    """
    if height <= 0 or base_height <= 0:
        raise ValueError(f"heights must be positive, got {height} and {base_height}")
    return max(1, int(math.floor(base_radius * height / base_height + 0.5)))


def proximity_mask(
    depth: np.ndarray,
    segmentation: np.ndarray,
    K: np.ndarray,
    taxel_points_cam: np.ndarray,
    forces: np.ndarray,
    d_max: float = 0.05,
    f_min: float = 2.0,
    radius_px: float | None = None,
    robot_id: int = 1,
    object_id: int = 2,
) -> np.ndarray:
    """Proximity mask ``M_t = clip(max(M_vis, M_tax), 0, 1)`` (paper, Appendix B1).

    Args:
        depth: (H, W) depth along the optical axis, metres.
        segmentation: (H, W) integer class ids (robot_id, object_id, anything else = background).
        K: (3, 3) intrinsics.
        taxel_points_cam: (N, 3) taxel centres in the camera frame, metres.
        forces: (N,) taxel normal forces, Newtons.
        d_max: metres (paper: 0.05).
        f_min: Newtons (paper: 2).
        radius_px: taxel disk radius in pixels; None uses ``radius_for_resolution(H)``.
        robot_id, object_id: class ids.

    Returns:
        (H, W) float32 in [0, 1].

    Examples:
        >>> K = intrinsics_from_fovy(45.0, 64, 64)
        >>> depth = np.ones((64, 64), np.float32)
        >>> seg = np.zeros((64, 64), np.int64)
        >>> m = proximity_mask(depth, seg, K, np.array([[0.0, 0.0, 1.0]]), np.array([5.0]))
        >>> m.dtype, m.shape, float(m[31, 31]), float(m.max())  # one disk at the centre
        (dtype('float32'), (64, 64), 1.0, 1.0)
    """
    depth = np.asarray(depth)
    if radius_px is None:
        radius_px = radius_for_resolution(depth.shape[0])
    m_vis = visual_proximity(depth, segmentation, K, d_max, robot_id, object_id)
    m_tax = taxel_indicator(depth.shape, taxel_points_cam, forces, K, f_min, radius_px)
    return np.clip(np.maximum(m_vis, m_tax), 0.0, 1.0)


# ----------------------------------------------------------------------------------------------
# segmentation sources


@runtime_checkable
class Segmenter(Protocol):
    """Anything that turns an RGB image into per-pixel class ids (robot_id, object_id, ...)."""

    def __call__(self, rgb: np.ndarray, **context: Any) -> np.ndarray:
        """rgb (H, W, 3) uint8 -> segmentation (H, W) integer class ids."""
        ...


class GroundTruthSegmenter:
    """Returns the simulator's ground-truth segmentation, passed as ``segmentation=`` context.

    Examples:
        >>> seg = np.zeros((4, 4), np.int64)
        >>> GroundTruthSegmenter()(np.zeros((4, 4, 3), np.uint8), segmentation=seg) is seg
        True
    """

    def __call__(self, rgb: np.ndarray, **context: Any) -> np.ndarray:
        if "segmentation" not in context:
            raise KeyError(
                "GroundTruthSegmenter needs the simulator's segmentation: "
                "call it as segmenter(rgb, segmentation=seg)"
            )
        seg = np.asarray(context["segmentation"])
        if seg.shape != np.shape(rgb)[:2]:
            raise ValueError(f"segmentation shape {seg.shape} != image shape {np.shape(rgb)[:2]}")
        if not np.issubdtype(seg.dtype, np.integer):
            raise TypeError(f"segmentation must hold integer class ids, got dtype {seg.dtype}")
        return seg


class YoloSegmenter:
    """Instance segmentation with an Ultralytics YOLO(11)-seg model, as on the real robot.

    Each detected instance whose class name appears in ``class_ids`` paints its mask with that id
    (higher-confidence instances drawn last, so they win overlaps); all other pixels get
    ``background_id``. ``ultralytics`` is imported here, not at module import, and is not a
    dependency of tactic: ``pip install ultralytics`` to use this class.

    Args:
        weights: path to the trained ``.pt`` (or exported ``.engine``/``.onnx``) weights.
        class_ids: model class name -> segmentation id, e.g. ``{"robot": 1, "maze": 2}``.
        conf: minimum detection confidence.
        device: inference device passed to Ultralytics (None: its default).
        background_id: id of unassigned pixels.
    """

    def __init__(
        self,
        weights: str | PathLike,
        class_ids: Mapping[str, int],
        conf: float = 0.25,
        device: str | None = None,
        background_id: int = 0,
    ) -> None:
        try:
            from ultralytics import YOLO
        except ImportError as err:
            raise ImportError(
                "YoloSegmenter needs the optional package ultralytics: pip install ultralytics"
            ) from err
        self.model = YOLO(str(weights))
        self.class_ids = dict(class_ids)
        self.conf = conf
        self.device = device
        self.background_id = background_id

    def __call__(self, rgb: np.ndarray, **context: Any) -> np.ndarray:
        """rgb (H, W, 3) uint8 -> segmentation (H, W) int64."""
        rgb = np.asarray(rgb)
        height, width = rgb.shape[:2]
        seg = np.full((height, width), self.background_id, dtype=np.int64)
        # Ultralytics reads numpy images as BGR (OpenCV order); retina_masks returns masks at the
        # input resolution.
        kwargs: dict[str, Any] = {"conf": self.conf, "retina_masks": True, "verbose": False}
        if self.device is not None:
            kwargs["device"] = self.device
        result = self.model.predict(np.ascontiguousarray(rgb[..., ::-1]), **kwargs)[0]
        if result.masks is None or len(result.masks) == 0:
            return seg
        masks = result.masks.data.cpu().numpy() > 0.5  # (n, h, w)
        if masks.shape[1:] != (height, width):
            import cv2

            nearest = cv2.INTER_NEAREST
            masks = np.stack(
                [
                    cv2.resize(m.astype(np.uint8), (width, height), interpolation=nearest)
                    for m in masks
                ]
            ).astype(bool)
        classes = result.boxes.cls.cpu().numpy().astype(np.int64)
        scores = result.boxes.conf.cpu().numpy()
        for i in np.argsort(scores):
            name = result.names[int(classes[i])]
            if name in self.class_ids:
                seg[masks[i]] = self.class_ids[name]
        return seg
