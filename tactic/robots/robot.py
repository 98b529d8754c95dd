"""Batched kinematics of an arm with a tactile skin.

The chain is parsed by pytorch-kinematics from the robot's MJCF; forward kinematics and
Jacobians are then evaluated by a tensorised recursion over the joints (one batched 4x4
product per joint, no per-sample loops), which is what planners need for (N, H, 7) rollouts.
Point Jacobians use ``J[:, j] = z_j x (p - o_j)`` from the same FK pass. Both are checked
against pytorch-kinematics and against MuJoCo (``mj_jac``) in the tests.

Frames: everything is expressed in the robot base frame, which is the world frame of the
simulated scenes (the base sits at the origin).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from tactic.registry import Registry
from tactic.robots.assets import DATA_DIR, kinematic_mjcf, kinova3_xml_path, panda_xml_path

DEFAULT_ROBOT = "kinova3"  # the robot every builder uses unless told otherwise


@dataclass(frozen=True)
class TaxelLayout:
    """A tactile skin as data: one pad per row, in the fixed taxel ordering.

    Attributes:
        links: link (body) name of each pad, length N_s.
        groups: mount name of each pad (e.g. ``"forearm"``).
        positions: (N_s, 3) pad centres in their link frame, m.
        normals: (N_s, 3) outward unit normals in their link frame.
        axes: (N_s, 3) long axis of the carrying link, in its frame.
        pad_size: (width, height) of a pad, m.
        name: the layout's name (e.g. ``"kinova-22"``, ``"sim"``).
        path: the JSON file it was read from ("" when built in code).
    """

    links: tuple[str, ...]
    groups: tuple[str, ...]
    positions: torch.Tensor
    normals: torch.Tensor
    axes: torch.Tensor
    pad_size: tuple[float, float]
    name: str = ""
    path: str = ""

    @property
    def n(self) -> int:
        return len(self.links)

    def tangents(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Pad tangent axes (N_s, 3) each: t1 along the link axis, t2 = n x t1."""
        n = self.normals
        t1 = self.axes - (self.axes * n).sum(-1, keepdim=True) * n
        t1 = t1 / t1.norm(dim=-1, keepdim=True)
        return t1, torch.cross(n, t1, dim=-1)

    @classmethod
    def from_json(cls, path: str | Path, name: str | None = None) -> TaxelLayout:
        """Read a layout file; ``name`` defaults to the file's ``"name"`` entry, else its stem."""
        spec = json.loads(Path(path).read_text())
        rows = spec["taxels"]
        if [r["index"] for r in rows] != list(range(len(rows))):
            raise ValueError(f"{path}: taxel indices must be 0..N-1 in order")
        f64 = torch.float64
        return cls(
            links=tuple(r["link"] for r in rows),
            groups=tuple(r["group"] for r in rows),
            positions=torch.tensor([r["position"] for r in rows], dtype=f64),
            normals=torch.nn.functional.normalize(
                torch.tensor([r["normal"] for r in rows], dtype=f64), dim=-1
            ),
            axes=torch.tensor([r["axis"] for r in rows], dtype=f64),
            pad_size=tuple(spec["pad_size"]),
            name=name or spec.get("name", Path(path).stem),
            path=str(path),
        )


def _cross(a: torch.Tensor, b: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Cross product over ``dim`` (size 3) with broadcasting.

    Written out by components: ``torch.linalg.cross`` with broadcast operands takes a slow
    path (about 20 ms for 30000 x 2 x 7 triples on one CPU core, 10x these six products).
    """
    a0, a1, a2 = a.unbind(dim)
    b0, b1, b2 = b.unbind(dim)
    sub = torch.addcmul  # x * y - u * v as one product and one fused multiply-add
    return torch.stack(
        [
            sub(a1 * b2, a2, b1, value=-1),
            sub(a2 * b0, a0, b2, value=-1),
            sub(a0 * b1, a1, b0, value=-1),
        ],
        dim,
    )


def _axis_angle(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) about a fixed unit ``axis`` (3,) by ``angle`` (...)."""
    x, y, z = axis.unbind()
    c, s = torch.cos(angle), torch.sin(angle)
    C = 1 - c
    rows = [
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


class Robot(torch.nn.Module):
    """A serial arm with a taxel skin; all methods batch over leading dimensions.

    Build one with :func:`load_robot`. Move it with ``.to(device, dtype)`` like any module;
    inputs must match its dtype and device.

    Attributes:
        name: registry name.
        joint_names: the n actuated joints, base to hand.
        link_names: bodies carried by each joint (link i moves with joints 0..i).
        ee_link: end-effector frame name.
        q_min, q_max: (n,) joint limits, rad (continuous joints get +-``continuous_limit``).
        qd_max: (n,) joint speed limits, rad/s.
        layout: the :class:`TaxelLayout`.
        armature: (n,) reflected rotor inertia per joint added in simulation, kg m^2.
        gravcomp: whether the arm compensates its own weight (the simulator applies
            MuJoCo's body ``gravcomp`` to every body of the robot's file).
        kp, kd: (n,) default gains of the simulated joint impedance law, N m / rad and
            N m s / rad (:mod:`tactic.envs.control`).
        q_home: (n,) a collision-free rest configuration, rad (the default episode start).

    Examples:
        >>> robot = load_robot()
        >>> q = torch.zeros(100, 8, 7, dtype=torch.float64)
        >>> robot.taxel_jacobians(q).shape
        torch.Size([100, 8, 22, 3, 7])
    """

    def __init__(
        self,
        name: str,
        xml_path: Path,
        layout: TaxelLayout,
        ee_link: str,
        qd_max: list[float],
        continuous_limit: float,
        armature: tuple[float, ...] | None = None,
        gravcomp: bool = True,
        kp: tuple[float, ...] | None = None,
        kd: tuple[float, ...] | None = None,
        q_home: tuple[float, ...] | None = None,
    ) -> None:
        super().__init__()
        import pytorch_kinematics as pk

        self.name = name
        self.xml_path = Path(xml_path)
        self.layout = layout
        self.ee_link = ee_link
        self.gravcomp = bool(gravcomp)
        # pytorch-kinematics parses float32 reliably; convert after building (see notes)
        chain = pk.build_chain_from_mjcf(kinematic_mjcf(self.xml_path)).to(dtype=torch.float64)
        self.chain = chain
        self.joint_names = tuple(chain.get_joint_parameter_names())
        n = len(self.joint_names)
        frames = chain.forward_kinematics(torch.zeros(1, n, dtype=torch.float64))
        # links carried by each joint, in chain order
        links = []
        for frame_name in frames:
            f = chain.find_frame(frame_name)
            if f is not None and f.joint.joint_type != "fixed":
                links.append(frame_name)
        if len(links) != n:
            raise ValueError(f"{xml_path}: expected {n} moving links, found {links}")
        self.link_names = tuple(links)
        axes, fixed = [], []
        prev = torch.eye(4, dtype=torch.float64)
        for link in links:
            f = chain.find_frame(link)
            if not torch.allclose(f.joint.offset.get_matrix().double(), torch.eye(4).double()):
                raise ValueError(f"{link}: joints off the body origin are not supported")
            here = frames[link].get_matrix()[0].double()
            fixed.append(torch.linalg.solve(prev, here))  # parent -> this link at q = 0
            axes.append(f.joint.axis.double())
            prev = here
        ee = frames[ee_link].get_matrix()[0].double()
        self.register_buffer("_fixed", torch.stack(fixed))  # (n, 4, 4)
        self.register_buffer("_axes", torch.stack(axes))  # (n, 3)
        # every Gen3 joint turns about its body's z axis: use the cheap closed form
        self._z_axes = bool(torch.allclose(self._axes, torch.tensor([0.0, 0.0, 1.0]).double()))
        self.register_buffer("_ee_offset", torch.linalg.solve(prev, ee))  # last link -> ee
        lo, hi = (torch.tensor(x, dtype=torch.float64) for x in chain.get_joint_limits())
        unlimited = (lo == 0) & (hi == 0)
        self.register_buffer("q_min", torch.where(unlimited, -continuous_limit, lo))
        self.register_buffer("q_max", torch.where(unlimited, continuous_limit, hi))
        self.register_buffer("qd_max", torch.tensor(qd_max, dtype=torch.float64))
        # simulation and control constants: plain float tuples, untouched by .to()
        per_joint = {"armature": armature, "kp": kp, "kd": kd, "q_home": q_home}
        zeros = (0.0,) * n
        for key, value in per_joint.items():
            value = zeros if value is None else tuple(float(x) for x in value)
            if len(value) != n:
                raise ValueError(f"{name}: {key} needs {n} entries (one per joint), got {value}")
            setattr(self, key, value)
        link_of_taxel = torch.tensor([links.index(name) for name in layout.links])
        self.register_buffer("taxel_link", link_of_taxel)  # (N_s,)
        self.register_buffer("taxel_pos_local", layout.positions.clone())
        self.register_buffer("taxel_normal_local", layout.normals.clone())
        # joint j moves taxel k iff j <= link index of k
        dep = torch.arange(n)[None, :] <= link_of_taxel[:, None]
        self.register_buffer("_taxel_dep", dep.double())  # (N_s, n)
        self.double()

    # ------------------------------------------------------------------ basics
    @property
    def n_dof(self) -> int:
        return len(self.joint_names)

    @property
    def n_taxels(self) -> int:
        return self.layout.n

    def _check(self, q: torch.Tensor) -> None:
        if q.shape[-1] != self.n_dof:
            raise ValueError(f"q must end with {self.n_dof} joints, got shape {tuple(q.shape)}")
        if q.dtype != self._fixed.dtype or q.device != self._fixed.device:
            raise TypeError(
                f"q is {q.dtype} on {q.device} but the robot is {self._fixed.dtype} on "
                f"{self._fixed.device}; call robot.to(...) first"
            )

    def link_frames(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Link rotations (..., n, 3, 3) and origins (..., n, 3) in the base frame.

        Args:
            q: (..., n) joint positions, rad.
        """
        self._check(q)
        if not self._z_axes:
            return self._link_frames_general(q)
        rots, origins, _ = self._chain(q, keep=True)  # rotations column-first (3, 3, B)
        n, shp = self.n_dof, q.shape[:-1]
        R = torch.stack(rots, 0).permute(3, 0, 2, 1).reshape(*shp, n, 3, 3)
        return R, torch.stack(origins, 0).permute(2, 0, 1).reshape(*shp, n, 3)

    def _chain(self, q: torch.Tensor, keep: bool):
        """The FK recursion for z-axis joints, in a batch-last, column-first layout.

        The batch ``q.shape[:-1]`` is flattened to ``B`` and kept last, and a rotation is
        stored by columns: ``RT[c, i, b] = R_b[i, c]``, (3, 3, B); origins and joint axes
        are (3, B). With ``A = R_parent Fr`` the joint's rotation ``A Rz(q)`` has columns
        ``cos A0 + sin A1``, ``cos A1 - sin A0`` and ``A2``, so one plain GEMM of a constant
        (6, 3) block ``[Fr0, Fr1, Fr1, -Fr0, Fr2, Fp]^T`` against the parent's (3, 3B)
        columns gives every needed column and the origin offset as contiguous slabs; one
        multiply, one fused multiply-add and a concatenation finish the joint. That is
        several times faster on CPUs than batched 3 x 3 products over a batch-first layout
        (few ops for small batches, little memory traffic for large ones).

        Returns:
            lists of all link rotations (3, 3, B) column-first and origins (3, B), and the
            world joint axes stacked (3, n, B) when ``keep``, else the last link's rotation
            and origin.
        """
        qf = q.reshape(-1, q.shape[-1]).T.contiguous()  # (n, B)
        B = qf.shape[1]
        cos, sin = torch.cos(qf).unbind(0), torch.sin(qf).unbind(0)
        rots, origins = [], []
        RT = p = None
        for j, W in enumerate(self._chain_constants()):
            if RT is None:  # parent is the base frame: the blocks themselves
                x, y, z, off = W[:, :, None].expand(6, 3, B).split((2, 2, 1, 1))
                p = off[0]
            else:
                # out[d, i] = (R_parent M)[i, d]: the needed columns and the origin offset
                x, y, z, off = (W @ RT.view(3, -1)).view(6, 3, B).split((2, 2, 1, 1))
                p = p + off[0]
            RT = torch.cat([torch.addcmul(x * cos[j], y, sin[j]), z], 0)
            if keep:
                rots.append(RT)
                origins.append(p)
        if not keep:
            return RT, p
        # Rz(q) keeps the third column: the joint axes are the rotations' third columns
        return rots, origins, torch.stack([r[2] for r in rots], 1)

    def _chain_constants(self) -> list[torch.Tensor]:
        """Per joint, the (6, 3) block ``[Fr0, Fr1, Fr1, -Fr0, Fr2, Fp]^T`` of its fixed
        parent-to-joint offset (see :meth:`_chain`), cached (refreshed after ``.to()``)."""
        cache = getattr(self, "_chain_cache", None)
        if cache is None or cache[0] is not self._fixed:
            with torch.inference_mode(False):  # ordinary tensors, also if first built there
                cache = (self._fixed, self._build_chain_constants())
            self._chain_cache = cache
        return cache[1]

    def _build_chain_constants(self) -> list[torch.Tensor]:
        consts = []
        for F in self._fixed:
            Fr, Fp = F[:3, :3], F[:3, 3]
            consts.append(torch.stack([Fr[:, 0], Fr[:, 1], Fr[:, 1], -Fr[:, 0], Fr[:, 2], Fp]))
        return consts

    def _ee_soa(self, RT: torch.Tensor, p: torch.Tensor, shp) -> tuple[torch.Tensor, torch.Tensor]:
        """End-effector pose from the last link's column-first (3, 3, B) rotation and (3, B)
        origin, batch-first: (..., 3), (..., 3, 3)."""
        off_pT, off_rT = self._ee_constants()
        B = p.shape[-1]
        cols = RT.reshape(3, -1)
        p_ee = p + (off_pT @ cols).view(3, B)  # R off_p
        R_eeT = (off_rT @ cols).view(3, 3, B)  # columns of R off_R
        return p_ee.T.reshape(*shp, 3), R_eeT.permute(2, 1, 0).reshape(*shp, 3, 3)

    def _ee_constants(self) -> tuple[torch.Tensor, torch.Tensor]:
        cache = getattr(self, "_ee_cache", None)
        if cache is None or cache[0] is not self._ee_offset:
            off = self._ee_offset
            with torch.inference_mode(False):  # ordinary tensors, also if first built there
                cache = (off, (off[:3, 3].contiguous(), off[:3, :3].T.contiguous()))
            self._ee_cache = cache
        return cache[1]

    def _taxel_frames_soa(self, q: torch.Tensor, idx, normals: bool = True):
        """One batch-last FK pass for taxels ``idx``: link rotations (list of (3, 3, B)),
        taxel centres and outward normals (K, 3, B; normals None unless ``normals``), joint
        axes and origins (3, n, B), and the (K, n) joint-dependency mask."""
        link, pos, nrm, dep = self._select(idx)
        rots, origins, axes = self._chain(q, keep=True)
        links = link.tolist()
        B = origins[0].shape[-1]
        # R_l p_local + o_l per taxel: a (3,) x (3, 3B) product on the link's columns
        pk = torch.stack(
            [(pos[i] @ rots[l_].view(3, -1)).view(3, B) + origins[l_] for i, l_ in enumerate(links)]
        )
        nk = None
        if normals:
            nk = torch.stack(
                [(nrm[i] @ rots[l_].view(3, -1)).view(3, B) for i, l_ in enumerate(links)]
            )
        return rots, pk, nk, axes, torch.stack(origins, 1), dep

    def _link_frames_general(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        rots, origins = [], []
        R = p = None
        for j in range(self.n_dof):
            Fr, Fp = self._fixed[j, :3, :3], self._fixed[j, :3, 3]
            local = Fr @ _axis_angle(self._axes[j], q[..., j])
            if R is None:
                R, p = local, Fp.expand(*q.shape[:-1], 3)
            else:
                p = p + R @ Fp
                R = R @ local
            rots.append(R)
            origins.append(p)
        return torch.stack(rots, -3), torch.stack(origins, -2)

    def link_transforms(self, q: torch.Tensor) -> torch.Tensor:
        """Link poses in the base frame, (..., n, 4, 4) homogeneous transforms."""
        R, p = self.link_frames(q)
        T = torch.zeros(*R.shape[:-2], 4, 4, dtype=R.dtype, device=R.device)
        T[..., :3, :3] = R
        T[..., :3, 3] = p
        T[..., 3, 3] = 1
        return T

    def forward_kinematics(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Link transforms and end-effector transform: ((..., n, 4, 4), (..., 4, 4))."""
        links = self.link_transforms(q)
        return links, links[..., -1, :, :] @ self._ee_offset

    def _ee_from_frames(self, R: torch.Tensor, p: torch.Tensor):
        off = self._ee_offset
        return p[..., -1, :] + (R[..., -1, :, :] @ off[:3, 3:])[..., 0], R[..., -1, :, :] @ off[
            :3, :3
        ]

    # ------------------------------------------------------------ end effector
    def ee_pose(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """End-effector position (..., 3) in m and rotation matrix (..., 3, 3)."""
        self._check(q)
        if not self._z_axes:
            return self._ee_from_frames(*self.link_frames(q))
        R, p = self._chain(q, keep=False)
        return self._ee_soa(R, p, q.shape[:-1])

    def planning_kinematics(
        self, q: torch.Tensor, idx=None, normals: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One FK pass for rollouts: EE position (..., 3), rotation (..., 3, 3), and the
        normal Jacobian rows (..., K, n) of taxels ``idx`` along given ``normals`` (K, 3)
        (or the negated current pad normals). K = 0 when ``idx`` is None or empty.
        """
        if idx is None or len(idx) == 0:
            p, R = self.ee_pose(q)
            return p, R, q.new_zeros(*q.shape[:-1], 0, self.n_dof)
        if not self._z_axes:
            return self._planning_kinematics_general(q, idx, normals)
        self._check(q)
        shp, K, n = q.shape[:-1], len(idx), self.n_dof
        frozen = normals is not None and normals.ndim == 2  # one (K, 3) set for the batch
        rots, pk, n_out, z, o, dep = self._taxel_frames_soa(q, idx, normals=normals is None)
        p_ee, R_ee = self._ee_soa(rots[-1], o[:, -1], shp)
        # n_k . (z_j x (p_k - o_j)) = z_j . (p_k x n_k) + n_k . (o_j x z_j): no (K, n) cross
        m = _cross(o, z, dim=0)  # (3, n, B) joint-axis moments o_j x z_j
        if frozen:  # the moment term is one GEMM against the constant normals
            n_c = normals[:, :, None]  # (K, 3, 1)
            jn = (normals @ m.reshape(3, -1)).view(K, n, -1)
        else:
            if normals is None:
                n_c = -n_out
            else:
                n_c = normals.expand(*shp, K, 3).reshape(-1, K, 3).permute(1, 2, 0)  # (K, 3, B)
            jn = (n_c[:, :, None] * m[None]).sum(1)  # (K, n, B)
        w = _cross(pk, n_c, dim=1)  # (K, 3, B)
        for a in range(3):  # + sum_a w_a z_a, without a (K, 3, n, B) temporary
            jn = torch.addcmul(jn, w[:, a, None], z[a])
        jn = jn * dep[:, :, None]
        return p_ee, R_ee, jn.permute(2, 0, 1).reshape(*shp, K, n)

    def _planning_kinematics_general(self, q, idx, normals):
        (_, n_out, J), (Rl, o) = self._taxel_kinematics_general(q, idx)
        p_ee, R_ee = self._ee_from_frames(Rl, o)
        n_c = -n_out if normals is None else normals.expand_as(n_out)
        return p_ee, R_ee, (n_c[..., :, None, :] @ J)[..., 0, :]

    def _taxel_kinematics_general(self, q, idx):
        """Taxel (p, n, J) and the link frames (R, o), for any joint axes (batch-first)."""
        R, o = self.link_frames(q)
        p, n, dep = self._taxels_from_frames(R, o, idx)
        z = self._joint_axes_world(R)
        cols = _cross(z[..., None, :, :], p[..., :, None, :] - o[..., None, :, :])
        return (p, n, (cols * dep[..., None]).transpose(-1, -2)), (R, o)

    def ee_jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """Geometric end-effector Jacobian (..., 6, n): linear rows then angular rows."""
        R, o = self.link_frames(q)
        p_ee, _ = self._ee_from_frames(R, o)
        z = self._joint_axes_world(R)
        lin = _cross(z, p_ee[..., None, :] - o)  # (..., n, 3)
        return torch.cat([lin, z], -1).transpose(-1, -2)

    def _joint_axes_world(self, R: torch.Tensor) -> torch.Tensor:
        """World joint axes (..., n, 3) from link rotations (..., n, 3, 3)."""
        if self._z_axes:
            return R[..., :, 2]
        return (R @ self._axes[:, :, None])[..., 0]

    # ------------------------------------------------------------------ taxels
    def _select(self, idx: torch.Tensor | list[int] | None):
        if idx is None:
            return self.taxel_link, self.taxel_pos_local, self.taxel_normal_local, self._taxel_dep
        idx = torch.as_tensor(idx, device=self.taxel_link.device, dtype=torch.long)
        return (
            self.taxel_link[idx],
            self.taxel_pos_local[idx],
            self.taxel_normal_local[idx],
            self._taxel_dep[idx],
        )

    def _taxels_from_frames(self, R: torch.Tensor, o: torch.Tensor, idx=None):
        link, pos, nrm, dep = self._select(idx)
        Rk = R[..., link, :, :]  # (..., K, 3, 3)
        p = (Rk @ pos[:, :, None])[..., 0] + o[..., link, :]
        n = (Rk @ nrm[:, :, None])[..., 0]
        return p, n, dep

    def taxel_poses(self, q: torch.Tensor, idx=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Taxel centres (..., K, 3) in m and outward unit normals (..., K, 3), base frame.

        Args:
            q: (..., n) joint positions.
            idx: optional taxel indices (K,); all N_s taxels when None.
        """
        p, n, _ = self._taxels_from_frames(*self.link_frames(q), idx)
        return p, n

    def taxel_normals_at(self, q: torch.Tensor, idx=None) -> torch.Tensor:
        """Outward unit normal of each taxel at its own configuration, (..., K, 3).

        ``q`` (..., K, n) holds one configuration per taxel (taxel ``k`` of ``idx``, or of the
        skin, at ``q[..., k, :]``): the diagonal of ``taxel_poses(q)[1]`` without computing
        every taxel at every configuration (K^2 work: 85k taxel frames per particle for a
        291-taxel skin).
        """
        link, _, nrm, _ = self._select(idx)
        K = link.shape[0]
        if q.shape[-2] != K:
            raise ValueError(
                f"need one configuration per taxel ({K}), got q of shape {tuple(q.shape)}"
            )
        R, _ = self.link_frames(q)  # (..., K, n_links, 3, 3)
        Rk = R[..., torch.arange(K, device=link.device), link, :, :]  # (..., K, 3, 3)
        return (Rk @ nrm[:, :, None])[..., 0]

    def taxel_jacobians(self, q: torch.Tensor, idx=None) -> torch.Tensor:
        """Translational Jacobians at the taxel centres, (..., K, 3, n)."""
        return self.taxel_kinematics(q, idx)[2]

    def taxel_kinematics(
        self, q: torch.Tensor, idx=None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Positions (..., K, 3), outward normals (..., K, 3) and Jacobians (..., K, 3, n)."""
        self._check(q)
        if not self._z_axes:
            return self._taxel_kinematics_general(q, idx)[0]
        _, pk, nk, z, o, dep = self._taxel_frames_soa(q, idx)  # z, o: (3, n, B)
        shp, K = q.shape[:-1], pk.shape[0]
        # column j: z_j x (p_k - o_j) = z_j x p_k + o_j x z_j, zero for joints after the link
        cols = _cross(z[None], pk[:, :, None], dim=1) + _cross(o, z, dim=0)[None]  # (K, 3, n, B)
        cols = cols * dep[:, None, :, None]
        J = cols.permute(3, 0, 1, 2).reshape(*shp, K, 3, self.n_dof)
        return pk.permute(2, 0, 1).reshape(*shp, K, 3), nk.permute(2, 0, 1).reshape(*shp, K, 3), J

    def contact_rows_numpy(self, q: np.ndarray, idx) -> tuple[np.ndarray, np.ndarray]:
        """Contact normals (K, 3) (the paper's: negated outward pad normals) and normal
        Jacobian rows (K, n) of taxels ``idx`` at one configuration ``q`` (n,), float64.

        ``Jn_kj = n_k . (z_j x (p_k - o_j))`` as a triple product, without the (K, 3, n)
        Jacobian; this is what a planner needs once per control step.
        """
        if not self._z_axes:  # the general torch path, for one configuration
            qt = torch.as_tensor(q, dtype=self._fixed.dtype, device=self._fixed.device)
            _, n_out, J = self._taxel_kinematics_general(qt, idx)[0]
            n_c = -n_out.detach().cpu().double().numpy()
            return n_c, np.einsum("kc,kcj->kj", n_c, J.detach().cpu().double().numpy())
        pk, nk, z, o, dep = self._taxel_frames_numpy(q, idx)
        n_c = -nk
        d = pk[:, None, :] - o[None]  # (K, n, 3)
        # (d x n) . z, by components
        n0, n1, n2 = n_c[:, None, 0], n_c[:, None, 1], n_c[:, None, 2]
        d0, d1, d2 = d[..., 0], d[..., 1], d[..., 2]
        jn = (
            (d1 * n2 - d2 * n1) * z[:, 0]
            + (d2 * n0 - d0 * n2) * z[:, 1]
            + (d0 * n1 - d1 * n0) * z[:, 2]
        )
        return n_c, jn * dep

    def _taxel_frames_numpy(self, q: np.ndarray, idx):
        """Single-configuration FK in float64 NumPy: taxel centres and outward normals
        (K, 3), world joint axes and origins (n, 3), and the (K, n) dependency mask.

        The local transforms ``F_j Rz(q_j)`` of all joints are built at once (Rz mixes the
        first two columns), so the sequential part is one 4 x 4 product per joint.
        """
        fixed, link, pos, nrm, dep = self._numpy_buffers()
        if idx is not None:
            sel = np.asarray(idx.tolist() if isinstance(idx, torch.Tensor) else idx, np.int64)
            link, pos, nrm, dep = link[sel], pos[sel], nrm[sel], dep[sel]
        c, s = np.cos(q)[:, None], np.sin(q)[:, None]
        local = fixed.copy()  # (n, 4, 4)
        f0, f1 = fixed[:, :, 0], fixed[:, :, 1]
        local[:, :, 0] = c * f0 + s * f1
        local[:, :, 1] = c * f1 - s * f0
        frames = np.empty_like(local)
        G = frames[0] = local[0]
        for j in range(1, len(local)):
            G = frames[j] = G @ local[j]
        Gk = frames[link]  # (K, 4, 4)
        pk = (Gk[:, :3, :3] @ pos[:, :, None])[..., 0] + Gk[:, :3, 3]  # (K, 3)
        nk = (Gk[:, :3, :3] @ nrm[:, :, None])[..., 0]
        return pk, nk, frames[:, :3, 2], frames[:, :3, 3], dep

    def _numpy_buffers(self) -> tuple:
        """float64 NumPy copies of the fixed joint offsets (n, 4, 4) and of the layout
        buffers, refreshed after ``.to()``."""
        cache = getattr(self, "_np_cache", None)
        if cache is None or cache[0] is not self._fixed:
            bufs = (self._fixed, self.taxel_pos_local, self.taxel_normal_local, self._taxel_dep)
            f, pos, nrm, dep = (t.detach().cpu().double().numpy().copy() for t in bufs)
            link = self.taxel_link.detach().cpu().numpy().astype(np.int64)
            cache = (self._fixed, (f, link, pos, nrm, dep))
            self._np_cache = cache
        return cache[1]

    def normal_jacobians(self, q: torch.Tensor, idx=None, normals=None) -> torch.Tensor:
        """Normal Jacobian rows ``Jn_k = n_k^T J_k``, (..., K, n).

        The paper's sign convention: ``n_k`` is the negated outward pad normal, so it points
        away from the touched object and ``Jn_k u > 0`` is separation.

        Args:
            q: (..., n) joint positions.
            idx: optional taxel indices (K,).
            normals: optional (..., K, 3) contact normals to use instead of the current pad
                normals (the planner freezes the normals measured at time t).
        """
        _, n_out, J = self.taxel_kinematics(q, idx)
        n_c = -n_out if normals is None else normals
        return (n_c[..., :, None, :] @ J)[..., 0, :]

    def extra_repr(self) -> str:
        return f"name={self.name}, n_dof={self.n_dof}, n_taxels={self.n_taxels}"


# --------------------------------------------------------------------- registry
# Skin layouts per robot, by name, as files in ``DATA_DIR`` (all generated by
# scripts/make_taxel_layout.py). "kinova-22" is the paper's hardware skin (22 pads on four
# mounts); "sim" tiles every moving link's collision hull with the same pads, so that a
# simulated task senses the contacts it produces (the Panda has no hardware skin: "sim" only).
SKIN_LAYOUTS = {
    "kinova3": {"kinova-22": "kinova3_taxels.json", "sim": "kinova3_sim_taxels.json"},
    "panda": {"sim": "panda_sim_taxels.json"},
}
DEFAULT_SKIN = {"kinova3": "kinova-22", "panda": "sim"}


def load_layout(robot: str = DEFAULT_ROBOT, skin: str | None = None) -> TaxelLayout:
    """The skin layout ``skin`` of robot ``robot`` (its default when None).

    Raises:
        KeyError: for an unknown robot or layout name, listing the known ones.
    """
    if robot not in SKIN_LAYOUTS:
        raise KeyError(f"no skin layouts for robot {robot!r}; known robots: {sorted(SKIN_LAYOUTS)}")
    skin = skin or DEFAULT_SKIN[robot]
    files = SKIN_LAYOUTS[robot]
    if skin not in files:
        raise KeyError(f"unknown skin {skin!r} for {robot}; known skins: {sorted(files)}")
    return TaxelLayout.from_json(DATA_DIR / files[skin], name=skin)


ROBOTS: Registry[Robot] = Registry("robot")


@ROBOTS.register("kinova3", description="Kinova Gen3 7-DoF with a skin layout by name")
def build_kinova3(skin: str | None = None) -> Robot:
    """The Kinova Gen3 (robosuite's ``Kinova3`` model) with the skin layout ``skin``."""
    deg = torch.pi / 180
    return Robot(
        name="kinova3",
        xml_path=kinova3_xml_path(),
        layout=load_layout("kinova3", skin),
        ee_link="right_hand",
        # Gen3 datasheet: large actuators (joints 1-4) 79.6 deg/s, small (5-7) 69.9 deg/s.
        qd_max=[1.39, 1.39, 1.39, 1.39, 1.22, 1.22, 1.22],
        # continuous joints of the Gen3 are bounded to one turn each way for planning
        continuous_limit=2 * torch.pi,
        # harmonic-drive reflected inertia: keeps the 1 kHz impedance law well conditioned
        armature=(0.15, 0.15, 0.15, 0.15, 0.08, 0.08, 0.08),
        gravcomp=True,  # the Gen3's firmware compensates its own weight
        kp=(50.0, 50.0, 50.0, 50.0, 20.0, 20.0, 20.0),
        kd=(8.0, 8.0, 8.0, 8.0, 3.0, 3.0, 3.0),
        # hand retracted above the base, clear of the workspace in front of it
        q_home=(0.0, -20 * deg, 180 * deg, -130 * deg, 0.0, -30 * deg, 90 * deg),
    )


@ROBOTS.register("panda", description="Franka Emika Panda 7-DoF (no gripper), simulated skin")
def build_panda(skin: str | None = None) -> Robot:
    """The Franka Emika Panda (robosuite's ``Panda`` arm model, no gripper) with skin ``skin``.

    The end-effector frame is robosuite's ``right_hand``: the flange, 0.107 m past joint 7,
    where a gripper or tool is mounted. Joint limits are the MJCF's (the Panda's datasheet
    ranges); speed limits are not in the file and come from the datasheet.
    """
    return Robot(
        name="panda",
        xml_path=panda_xml_path(),
        layout=load_layout("panda", skin),
        ee_link="right_hand",
        # Franka Emika Panda datasheet: joints 1-4 2.175 rad/s, joints 5-7 2.61 rad/s
        qd_max=[2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61],
        continuous_limit=2 * torch.pi,  # unused: every Panda joint is limited
        armature=(0.1,) * 7,
        gravcomp=True,  # the Panda's controller compensates its own weight
        kp=(50.0, 50.0, 50.0, 50.0, 20.0, 20.0, 20.0),
        kd=(8.0, 8.0, 8.0, 8.0, 3.0, 3.0, 3.0),
        # robosuite's Panda rest posture: the hand above the table in front, pointing down
        q_home=(0.0, torch.pi / 16, 0.0, -5 * torch.pi / 6, 0.0, torch.pi - 0.2, torch.pi / 4),
    )


def load_robot(name: str = DEFAULT_ROBOT, skin: str | None = None) -> Robot:
    """Build a registered robot (float64, CPU; use ``.to(...)`` to move it).

    Args:
        name: robot name.
        skin: skin layout name (see ``SKIN_LAYOUTS``); the robot's default when None
            (``"kinova-22"`` for the Gen3).

    Raises:
        KeyError: for an unknown robot or skin name, listing the registered ones.

    Examples:
        >>> load_robot("kinova3", skin="sim").n_taxels
        168
        >>> load_robot("kinova3").layout.name
        'kinova-22'
    """
    return ROBOTS.make(name, skin=skin)
