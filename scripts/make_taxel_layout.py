"""Generate the skin layouts in ``tactic/robots/data/``: the Gen3's and the Panda's.

Each of the paper's four sensor mounts (upper arm = half-arm 2, forearm, spherical wrist 1
and 2) carries a ring of 50.8 mm x 50.8 mm pads around the link's long axis, in two staggered
axial bands (the pads are wider than a sixth of the link's circumference, so six cannot sit
side by side in one band). MuJoCo collides the convex hull of each link mesh, so pad centres
are placed exactly on that hull: a ray from the centre of the hull's cross-section at the
band, at the pad's angle about the link axis, exits the hull at the pad centre, and the
hull face there gives the outward normal.

Layouts (``--robot``, default ``kinova3``, and ``--layout``, default ``kinova-22``):

- ``kinova-22`` -> ``kinova3_taxels.json``: the hardware skin above (Gen3 only).
- ``sim`` -> ``kinova3_sim_taxels.json`` (``--robot panda``: ``panda_sim_taxels.json``, the
  Panda's links 1 to 7): the default simulated skin. The same 50.8 mm pads
  tile the collision hull of every moving link, the bracelet (the hand) included. Each hull
  is sampled densely (area-uniform points every ``SIM_SPACING`` on average); candidate pads
  sit on sample points, flat on the hull face there, and a greedy set cover adds, per link,
  the pad that covers the most still-uncovered samples until ``SIM_COVERAGE`` of the hull
  area is under some pad or a pad would add less than ``SIM_MIN_GAIN`` of it. "Under a pad"
  is the skin's attribution rule (``tactic.envs.skin``) with no tangential tolerance: inside
  the pad's square and within the depth band around its plane. The file records these
  parameters and the coverage reached per link (and, for the Gen3, the hardware layout's,
  on the same samples).

Run:  python scripts/make_taxel_layout.py [--robot kinova3|panda] [--layout kinova-22|sim]
      [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from tactic.envs.skin import SkinConfig
from tactic.robots.assets import DATA_DIR, kinova3_xml_path, panda_xml_path

PAD = 0.0508  # m, FlexiForce A502 sensing area side

# (group, link body, link axis in the link frame, reference radial direction, pads, bands in m
# along the axis from the link origin), listed from the base toward the hand.
MOUNTS = [
    ("upper_arm", "HalfArm2_Link", (0, 0, -1), (1, 0, 0), 6, (0.075, 0.140)),
    ("forearm", "forearm_link", (0, -1, 0), (1, 0, 0), 6, (0.125, 0.185)),
    ("wrist_1", "SphericalWrist1_Link", (0, 0, -1), (1, 0, 0), 5, (0.030, 0.078)),
    ("wrist_2", "SphericalWrist2_Link", (0, -1, 0), (1, 0, 0), 5, (0.055, 0.100)),
]


def ring_angles(n: int) -> list[tuple[int, float]]:
    """(band, angle) per pad: ceil(n/2) pads in band 0, the rest in band 1, staggered."""
    n_a, n_b = (n + 1) // 2, n // 2
    pads = [(0, 2 * math.pi * i / n_a) for i in range(n_a)]
    offset = math.pi / n_b if n_b % 2 == 0 else math.pi / n_a
    pads += [(1, offset + 2 * math.pi * i / n_b) for i in range(n_b)]
    return sorted(pads, key=lambda p: (p[0], p[1]))


def link_hull(model: mujoco.MjModel, body: int) -> ConvexHull:
    """Convex hull, in the body frame, of the body's collision mesh (what MuJoCo collides)."""
    geom = next(
        g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_group[g] == 0
    )
    mesh = model.geom_dataid[geom]
    adr, num = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    verts = model.mesh_vert[adr : adr + num]
    w, x, y, z = model.geom_quat[geom]
    rot = Rotation.from_quat([x, y, z, w]).as_matrix()
    return ConvexHull(verts @ rot.T + model.geom_pos[geom])


def exit_point(hull: ConvexHull, inside: np.ndarray, direction: np.ndarray):
    """Where the ray ``inside + t * direction`` leaves the hull, and that face's normal."""
    normals, offsets = hull.equations[:, :3], hull.equations[:, 3]
    rate = normals @ direction
    gap = -(normals @ inside + offsets)  # >= 0 inside
    t = np.where(rate > 1e-12, gap / np.where(rate > 1e-12, rate, 1.0), np.inf)
    face = int(np.argmin(t))
    return inside + t[face] * direction, normals[face]


def hardware_layout(model: mujoco.MjModel) -> dict:
    """The 22-pad hardware layout (``kinova-22``) as the JSON document."""
    taxels = []
    for group, link, axis, ref, n, bands in MOUNTS:
        hull = link_hull(model, model.body(link).id)
        axis_l = np.asarray(axis, float)
        e1 = np.asarray(ref, float)
        e2 = np.cross(axis_l, e1)
        for band, angle in ring_angles(n):
            s = bands[band]
            on_axis = s * axis_l
            # centre of the hull's cross-section at this band: the ring's axis point
            ext = [exit_point(hull, on_axis, sign * e)[0] for e in (e1, e2) for sign in (1, -1)]
            centre = (
                on_axis
                + 0.5 * (ext[0] + ext[1] - 2 * on_axis)
                + 0.5 * (ext[2] + ext[3] - 2 * on_axis)
            )
            radial = math.cos(angle) * e1 + math.sin(angle) * e2
            point, normal = exit_point(hull, centre, radial)
            taxels.append(
                {
                    "index": len(taxels),
                    "group": group,
                    "link": link,
                    "position": [round(float(x), 6) for x in point],
                    "normal": [round(float(x), 6) for x in normal],
                    "axis": [float(x) for x in axis_l],
                    "band": band,
                    "angle": round(angle, 6),
                }
            )
    layout = {
        "robot": "kinova3",
        "description": (
            "Gen3 tactile skin: 22 normal-force pads in four mounts, ordered from the base to "
            "the hand, inside a mount by axial band then angle about the link axis. Positions "
            "(pad centres on the collision hull) and outward unit normals (the hull face normal "
            "under the pad) are in the link (MuJoCo body) frame, metres. `axis` is the link's "
            "long axis; a pad's first tangent is `axis` projected onto the pad plane."
        ),
        "pad_size": [PAD, PAD],
        "taxels": taxels,
    }
    return layout


# ---------------------------------------------------------------- simulated skin
SIM_SPACING = 0.003  # m, mean distance between hull surface samples
SIM_CANDIDATE_EVERY = 3  # every 3rd sample is a candidate pad centre
SIM_COVERAGE = 0.97  # stop a link once this fraction of its hull area is under a pad
SIM_MIN_GAIN = 0.004  # ... or once the best next pad would add less than this fraction
SIM_SEED = 0

# (group, link body, long axis in the link frame), base to hand: every link a joint moves.
# Hardware mounts keep their group names (upper_arm = HalfArm2, forearm, wrist_1, wrist_2).
SIM_LINKS = [
    ("shoulder", "shoulder_link", (0, 0, -1)),
    ("half_arm_1", "HalfArm1_Link", (0, -1, 0)),
    ("upper_arm", "HalfArm2_Link", (0, 0, -1)),
    ("forearm", "forearm_link", (0, -1, 0)),
    ("wrist_1", "SphericalWrist1_Link", (0, 0, -1)),
    ("wrist_2", "SphericalWrist2_Link", (0, -1, 0)),
    ("bracelet", "Bracelet_Link", (0, 0, -1)),
]

# the Panda's moving links (robosuite's model, no gripper): link 7 carries the flange. The
# axes point from the joint toward the next one (or along the hull's longest extent).
PANDA_SIM_LINKS = [
    ("link1", "link1", (0, 0, -1)),
    ("link2", "link2", (0, -1, 0)),
    ("link3", "link3", (0, 0, -1)),
    ("link4", "link4", (0, 1, 0)),
    ("link5", "link5", (0, 0, -1)),
    ("link6", "link6", (1, 0, 0)),
    ("link7", "link7", (0, 0, 1)),
]


def surface_samples(hull: ConvexHull, spacing: float, rng: np.random.Generator):
    """Area-uniform points on the hull surface (S, 3) and their outward face normals (S, 3)."""
    tri = hull.points[hull.simplices]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    n = int(math.ceil(area.sum() / spacing**2))
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    a, b = rng.uniform(size=(2, n))
    flip = a + b > 1  # fold the unit square onto the triangle
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[face]
    points = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    return points, hull.equations[face, :3]


def pad_frames(normals: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rows t1, t2, n per pad, as ``TaxelLayout.tangents`` builds them.

    ``axis`` (K, 3) is the direction whose projection onto the pad plane is t1; callers pass
    a fallback where the link axis is near the normal (pads on a link's end caps).
    """
    t1 = axis - (axis * normals).sum(-1, keepdims=True) * normals
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    return np.stack([t1, np.cross(normals, t1), normals], 1)


def pad_axes(normals: np.ndarray, axis: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per pad, the link axis, or ``ref`` where the axis is within 25 deg of the normal."""
    cap = np.abs(normals @ axis) > math.cos(math.radians(25))
    return np.where(cap[:, None], ref[None], axis[None])


def under_pads(
    points: np.ndarray, centres: np.ndarray, frames: np.ndarray, half: float, cfg: SkinConfig
) -> np.ndarray:
    """(K, S) whether sample s lies under pad k: in its square and its depth band."""
    rel = np.einsum("kij,ksj->ksi", frames, points[None] - centres[:, None])  # (K, S, 3)
    return (
        (np.abs(rel[..., 0]) <= half)
        & (np.abs(rel[..., 1]) <= half)
        & (rel[..., 2] >= -cfg.depth_in)
        & (rel[..., 2] <= cfg.depth_out)
    )


def greedy_cover(cover: np.ndarray, target: float, min_gain: float) -> tuple[list[int], float]:
    """Greedy set cover on a (C, S) candidate-by-sample matrix: chosen rows, covered share."""
    covered = np.zeros(cover.shape[1], bool)
    chosen: list[int] = []
    weights = cover.astype(np.float32)
    S = cover.shape[1]
    while covered.mean() < target:
        gain = weights @ (~covered).astype(np.float32)  # (C,) newly covered samples
        best = int(np.argmax(gain))
        if gain[best] < min_gain * S:
            break
        chosen.append(best)
        covered |= cover[best]
    return chosen, float(covered.mean())


def sim_layout(
    model: mujoco.MjModel,
    hardware: dict | None,
    links: list = SIM_LINKS,
    robot: str = "kinova3",
) -> dict:
    """The simulated full-coverage layout (``sim``) of ``links`` as the JSON document.

    ``hardware`` (the Gen3's ``kinova-22`` document, or None) is measured on the same samples.
    """
    cfg = SkinConfig()
    half = PAD / 2
    rng = np.random.default_rng(SIM_SEED)
    taxels, coverage = [], {}
    hw = hardware["taxels"] if hardware is not None else []
    for group, link, axis in links:
        hull = link_hull(model, model.body(link).id)
        axis_l = np.asarray(axis, float)
        ref = np.roll(axis_l, 1)  # a unit vector normal to the (coordinate) axis
        points, normals = surface_samples(hull, SIM_SPACING, rng)
        cand = np.arange(0, len(points), SIM_CANDIDATE_EVERY)
        c_axes = pad_axes(normals[cand], axis_l, ref)
        frames = pad_frames(normals[cand], c_axes)
        cover = np.concatenate(
            [
                under_pads(points, points[cand[i : i + 256]], frames[i : i + 256], half, cfg)
                for i in range(0, len(cand), 256)
            ]
        )
        chosen, share = greedy_cover(cover, SIM_COVERAGE, SIM_MIN_GAIN)
        # the hardware pads of this link, on the same samples
        hw_rows = [t for t in hw if t["link"] == link]
        hw_share = 0.0
        if hw_rows:
            c = np.array([t["position"] for t in hw_rows])
            n = np.array([t["normal"] for t in hw_rows])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            f = pad_frames(n, np.array([t["axis"] for t in hw_rows], float))
            hw_share = float(under_pads(points, c, f, half, cfg).any(0).mean())
        coverage[link] = {
            "pads": len(chosen),
            "hull_area_m2": round(float(hull.area), 5),
            "covered": round(share, 4),
        }
        if hardware is not None:
            coverage[link]["covered_by_kinova_22"] = round(hw_share, 4)
        # order pads along the link axis, then by angle about it
        sel = cand[chosen]
        s_ax = points[sel] @ axis_l
        e2 = np.cross(axis_l, ref)
        ang = np.mod(np.arctan2(normals[sel] @ e2, normals[sel] @ ref), 2 * math.pi)
        order = np.lexsort((ang, np.round(s_ax / PAD)))
        for j in order:
            k = sel[j]
            taxels.append(
                {
                    "index": len(taxels),
                    "group": group,
                    "link": link,
                    "position": [round(float(x), 6) for x in points[k]],
                    "normal": [round(float(x), 6) for x in normals[k]],
                    "axis": [float(x) for x in c_axes[chosen[j]]],
                    "s": round(float(s_ax[j]), 6),
                    "angle": round(float(ang[j]), 6),
                }
            )
    area = sum(v["hull_area_m2"] for v in coverage.values())
    who = {
        "kinova3": "Simulated Gen3 tactile skin: the hardware's 50.8 mm x 50.8 mm normal-force "
        "pads tiling the collision hull of every moving link (shoulder to bracelet), ordered ",
        "panda": "Simulated Panda tactile skin: the Gen3 hardware's 50.8 mm x 50.8 mm "
        "normal-force pads tiling the collision hull of every moving link (link1 to link7, "
        "the flange included; the model has no gripper), ordered ",
    }[robot]
    script = "scripts/make_taxel_layout.py --layout sim"
    if robot != "kinova3":
        script = f"scripts/make_taxel_layout.py --robot {robot} --layout sim"
    return {
        "robot": robot,
        "name": "sim",
        "description": who
        + (
            "from the base to the hand, inside a link by position along the link axis (`s`, "
            "m, binned by the pad size) then angle of the normal about it (`angle`, rad). "
            "Positions (pad centres on the collision hull) and outward unit normals (the hull "
            "face normal under the pad) are in the link (MuJoCo body) frame, metres. A pad's "
            "first tangent is `axis` projected onto the pad plane: the link's long axis, or a "
            "reference direction normal to it for pads on the link's end caps. Pads may "
            "overlap where flat squares tile a curved hull; the skin attributes a contact to "
            "the nearest covering pad, so no force is counted twice."
        ),
        "generator": {
            "script": script,
            "sample_spacing_m": SIM_SPACING,
            "candidate_every": SIM_CANDIDATE_EVERY,
            "coverage_target": SIM_COVERAGE,
            "min_gain": SIM_MIN_GAIN,
            "seed": SIM_SEED,
            "depth_band_m": [cfg.depth_in, cfg.depth_out],
            "tangent_tolerance_m": 0.0,
        },
        "coverage": coverage,
        "pad_area_over_hull_area": round(len(taxels) * PAD**2 / area, 3),
        "pad_size": [PAD, PAD],
        "taxels": taxels,
    }


LAYOUT_FILES = {
    "kinova3": {"kinova-22": "kinova3_taxels.json", "sim": "kinova3_sim_taxels.json"},
    "panda": {"sim": "panda_sim_taxels.json"},
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=sorted(LAYOUT_FILES), default="kinova3")
    parser.add_argument("--layout", choices=["kinova-22", "sim"], default=None,
                        help="default: kinova-22 for the Gen3, sim for the Panda")  # fmt: skip
    parser.add_argument("--out", help="output file (default: the layout's file in DATA_DIR)")
    args = parser.parse_args(argv)
    files = LAYOUT_FILES[args.robot]
    layout_name = args.layout or next(iter(files))
    if layout_name not in files:
        parser.error(f"robot {args.robot} has the layouts {sorted(files)}, not {layout_name!r}")
    if args.robot == "kinova3":
        model = mujoco.MjModel.from_xml_path(str(kinova3_xml_path()))
        layout = hardware_layout(model)
        if layout_name == "sim":
            layout = sim_layout(model, layout)
    else:
        model = mujoco.MjModel.from_xml_path(str(panda_xml_path()))
        layout = sim_layout(model, None, PANDA_SIM_LINKS, robot=args.robot)
    out = Path(args.out) if args.out else DATA_DIR / files[layout_name]
    out.write_text(json.dumps(layout, indent=1) + "\n")
    print(f"wrote {len(layout['taxels'])} taxels to {out}")


if __name__ == "__main__":
    main()
