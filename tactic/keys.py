"""The one vocabulary of the package: every TensorDict key lives here.

Producers (simulated environments, datasets, the real robot) and consumers
(models, planners, evaluation) import these constants instead of writing key
strings, so a key is renamed in one place.

Shapes below are per environment step, without batch dimensions.

Segmentation class ids (``("observation", "segmentation")``):

====  ==========  =========================================
id    name        meaning
====  ==========  =========================================
0     BACKGROUND  floor, walls, sky, anything not below
1     ROBOT       any geom of the arm
2     OBJECT      task objects the arm may touch (maze poles)
====  ==========  =========================================
"""

from __future__ import annotations

# segmentation class ids
BACKGROUND = 0
ROBOT = 1
OBJECT = 2
SEGMENTATION_CLASSES = {"background": BACKGROUND, "robot": ROBOT, "object": OBJECT}

OBS = "observation"

# observation entries
RGB = (OBS, "rgb")  # uint8 (H, W, 3)
DEPTH = (OBS, "depth")  # float32 (H, W), metres along the optical axis
SEGMENTATION = (OBS, "segmentation")  # int64 (H, W), ids above
PROXIMITY = (OBS, "proximity")  # float32 (H, W) in [0, 1], proximity mask M_t
TACTILE = (OBS, "tactile")  # float32 (N_s,), taxel normal forces in Newtons (N_s: the skin's)
Q = (OBS, "q")  # float32 (n,), joint positions in rad (n: the robot's joints)
QD = (OBS, "qd")  # float32 (n,), joint velocities in rad/s
EE_POS = (OBS, "ee_pos")  # float32 (3,), end-effector position in the base frame, m
EE_QUAT = (OBS, "ee_quat")  # float32 (4,), end-effector orientation, (w, x, y, z)

# goal specification
GOAL = "goal"
GOAL_POS = (GOAL, "ee_pos")  # float32 (3,), target end-effector position, m
GOAL_QUAT = (GOAL, "ee_quat")  # float32 (4,), target end-effector orientation (w, x, y, z)
GOAL_Q = (GOAL, "q")  # float32 (n,), a joint configuration reaching the target (IK)
# a goal that is a path (Bed Bathing): the points to wipe and which of them are done; the
# entries above then hold the active point's target (the subgoal being followed)
GOAL_WIPE_POINTS = (GOAL, "wipe_points")  # float32 (K, 3) points on the skin, m
GOAL_WIPE_DONE = (GOAL, "wipe_done")  # float32 (K,), 1 where a point has been wiped
# a goal that is a particle set (Granular): the target pile's sphere centres
GOAL_PARTICLES = (GOAL, "particles")  # float32 (N, 3), target particle positions, m

# action
ACTION = "action"  # float32 (n,), commanded joint velocity in rad/s

# per-step outcome (written under "next" by EnvBase.step)
REWARD = "reward"  # float32 (1,)
DONE = "done"  # bool (1,)
TERMINATED = "terminated"  # bool (1,)
TRUNCATED = "truncated"  # bool (1,)

INFO = "info"
SUCCESS = (INFO, "success")  # bool (1,), end-effector inside the goal tolerance
FORCE_VIOLATION = (INFO, "force_violation")  # bool (1,), any taxel above F_safe
ACTION_CLIPPED = (INFO, "action_clipped")  # bool (1,), the command was clipped to limits
GOAL_DIST = (INFO, "goal_distance")  # float32 (1,), end-effector distance to goal, m
UNSENSED_FORCE = (INFO, "unsensed_force")  # float32 (1,), contact force on uncovered regions, N
# a task with a person (Bed Bathing): what the robot does to them
WIPE_COVERAGE = (INFO, "wipe_coverage")  # float32 (1,), fraction of the wipe points wiped
TOOL_FORCE = (INFO, "tool_force")  # float32 (1,), normal force of the tool on the wiped limb, N
PERSON_FORCE = (INFO, "person_force")  # float32 (1,), largest push of one robot body on them, N
PERSON_FORCE_VIOLATION = (INFO, "person_force_violation")  # bool (1,), PERSON_FORCE above F_safe
# a task with particles (Granular): the simulator's sphere centres (privileged state, for
# metrics and particle readouts; no controller observes it). GOAL_DIST is then the Chamfer
# distance of these to GOAL_PARTICLES, m
PARTICLES = (INFO, "particles")  # float32 (N, 3), particle positions, m

# per-step quantities the planner computes once and shares with rollout models (they are
# written to a shallow copy of the state; a model that does not know them ignores them)
PLAN = "plan"
PLAN_CONTACT_IDX = (PLAN, "contact_idx")  # int64 (K,), active taxels (force > f_min)
PLAN_CONTACT_FORCE = (PLAN, "contact_force")  # (K,) their measured forces, N
PLAN_CONTACT_NORMAL = (PLAN, "contact_normal")  # (K, 3) their contact normals at q_t
PLAN_CONTACT_JN = (PLAN, "contact_jn")  # (K, n) their normal Jacobian rows n_k^T J_k(q_t)


def nxt(key: str | tuple[str, ...]) -> tuple[str, ...]:
    """The same key under ``"next"``: ``nxt(REWARD) == ("next", "reward")``."""
    return ("next", *((key,) if isinstance(key, str) else key))
