"""Rollout models: (state TensorDict, actions (N, H, n)) -> rollout TensorDict (N, H, ...).

A rollout model predicts, in one batched call, what a batch of candidate joint-velocity
sequences would do. The planner only sees this interface, so the analytical kinematics
(``KinematicRollout``, the paper's F_k), the learned latent model and the hybrid of both
are interchangeable, and a user's own world model plugs in by implementing ``rollout``
(the :class:`~tactic.planners.interfaces.RolloutModel` Protocol):

    class MyWorldModel:
        def rollout(self, state: TensorDictBase, actions: Tensor) -> TensorDictBase:
            z = self.encode(state)                     # whatever the model needs
            z_hat = self.predict(z, actions)           # (N, H, d)
            return TensorDict({"latent": z_hat, **kinematic_entries}, batch_size=actions.shape[:2])

and a cost function that reads the entries it writes (see :mod:`tactic.planners.costs`).

Keys written by :class:`KinematicRollout` (batch (N, H)):
    ``q`` (N, H, n) predicted joints, ``qd`` (N, H, n) = actions, ``dq`` (N, H, n) the
    per-step joint increment, ``ee_pos`` (N, H, 3), ``ee_rot`` (N, H, 3, 3), and for the
    K contacts active at time t: ``contact_jn`` (N, H, K, n), the normal Jacobian rows
    ``n_{k,t}^T J_k(q_hat_{t+i})`` with normals frozen at time t.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from tactic import keys
from tactic.planners.interfaces import RolloutModel  # noqa: F401  (its old import path)
from tactic.robots import Robot

# rollout entries (flat keys of the rollout TensorDict)
R_Q, R_QD, R_DQ = "q", "qd", "dq"
R_EE_POS, R_EE_ROT = "ee_pos", "ee_rot"
R_CONTACT_JN = "contact_jn"


class KinematicRollout:
    """F_k: first-order integration of joint velocities plus forward kinematics.

    ``q_{t+i+1} = q_{t+i} + dt u_{t+i}``; end-effector pose by FK; for each contact active at
    time t (taxel force above ``f_min``) its normal Jacobian row at every predicted
    configuration with the normal frozen at t.

    Args:
        robot: kinematics (its dtype/device are used for the computation).
        dt: MPC time step, s (the paper's Delta t = 0.025).
        f_min: active-contact threshold, N.
    """

    def __init__(self, robot: Robot, dt: float = 0.025, f_min: float = 2.0) -> None:
        self.robot, self.dt, self.f_min = robot, dt, f_min

    def contacts(self, state: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Active taxel indices (K,) and their frozen contact normals (K, 3) at time t.

        Normals follow the paper's convention: the negated outward pad normal.
        """
        forces = state.get(keys.TACTILE)
        idx = torch.nonzero(forces > self.f_min).flatten()
        if idx.numel() == 0:
            return idx, self.robot.q_min.new_zeros(0, 3)
        shared = state.get(keys.PLAN_CONTACT_IDX, None)  # the planner's, at the same q_t
        if shared is not None and torch.equal(shared, idx):
            return idx, state.get(keys.PLAN_CONTACT_NORMAL).to(self.robot.q_min)
        q0 = state.get(keys.Q).to(self.robot.q_min)
        _, n_out = self.robot.taxel_poses(q0, idx)
        return idx, -n_out

    def rollout(self, state: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        """Kinematic rollout of ``actions`` (N, H, n) rad/s from ``state[keys.Q]`` (n,)."""
        robot = self.robot
        u = actions.to(robot.q_min)
        q0 = state.get(keys.Q).to(u)
        dq = self.dt * u  # (N, H, n)
        q = q0 + torch.cumsum(dq, dim=-2)  # (N, H, n): q_{t+1} .. q_{t+H}
        idx, normals = self.contacts(state)
        ee_pos, ee_rot, jn = robot.planning_kinematics(q, idx, normals)  # jn (N, H, K, n)
        out = {R_Q: q, R_QD: u, R_DQ: dq, R_EE_POS: ee_pos, R_EE_ROT: ee_rot, R_CONTACT_JN: jn}
        return TensorDict(out, batch_size=u.shape[:2], device=u.device)
