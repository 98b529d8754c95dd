"""Generate ``tactic/robots/data/kinova3_taxels.json``, the Gen3 skin layout.

Each of the paper's four sensor mounts (upper arm = half-arm 2, forearm, spherical wrist 1
and 2) carries a ring of 50.8 mm x 50.8 mm pads around the link's long axis, in two staggered
axial bands (the pads are wider than a sixth of the link's circumference, so six cannot sit
side by side in one band). MuJoCo collides the convex hull of each link mesh, so pad centres
are placed exactly on that hull: a ray from the centre of the hull's cross-section at the
band, at the pad's angle about the link axis, exits the hull at the pad centre, and the
hull face there gives the outward normal.

Run:  python scripts/make_taxel_layout.py
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from tactic.robots.assets import DATA_DIR, kinova3_xml_path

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


def main() -> None:
    model = mujoco.MjModel.from_xml_path(str(kinova3_xml_path()))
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
    out = DATA_DIR / "kinova3_taxels.json"
    out.write_text(json.dumps(layout, indent=1) + "\n")
    print(f"wrote {len(taxels)} taxels to {out}")


if __name__ == "__main__":
    main()
