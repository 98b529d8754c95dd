"""Keys and layout of the offline datasets (beyond :mod:`tactic.keys`).

One stored *row* per control step at 40 Hz. An episode of ``T`` executed commands has
``T + 1`` rows:

- row ``t`` holds observation ``o_t`` (all of ``keys.OBS``), the goal (``keys.GOAL``), the
  per-step flags computed with ``o_t`` (``keys.INFO``), the progress variables ``xi_t``
  (:data:`PROGRESS`) and the *executed* command ``a_t`` (``keys.ACTION``): the joint
  velocity applied after observing ``o_t``, which produced ``o_{t+1}``;
- the final row ``T`` has ``keys.DONE`` set (``TERMINATED`` on success, ``TRUNCATED`` at the
  time limit) and a zero action that was never executed (padding).

Stored dtypes equal those of :mod:`tactic.keys`, except the segmentation, which is stored as
uint8 (ids 0..2, lossless) and returned as int64 by the loader.
"""

from __future__ import annotations

from tactic import keys

# progress variables xi_t (paper Sec. IV-D / App. F), float32 (5,):
#   [0]    end-effector distance to the goal position, m
#   [1:4]  goal position minus end-effector position (base frame), m
#   [4]    geodesic angle between end-effector and goal orientation, rad
PROGRESS = (keys.INFO, "progress")
PROGRESS_DIM = 5
PROGRESS_NAMES = ("goal_distance", "dx", "dy", "dz", "rot_error")

# added by the loader to each window row, int64 (): episode number (position in the
# dataset's index) and the row's step index within its episode
EPISODE = "episode"
STEP = "step"

IMAGE_KEYS = (keys.RGB, keys.DEPTH, keys.SEGMENTATION, keys.PROXIMITY)

# per-row keys every stored episode must hold (image keys only when the dataset has images)
ROW_KEYS = (
    keys.TACTILE,
    keys.Q,
    keys.QD,
    keys.EE_POS,
    keys.EE_QUAT,
    keys.GOAL_POS,
    keys.GOAL_QUAT,
    keys.GOAL_Q,
    keys.ACTION,
    keys.SUCCESS,
    keys.FORCE_VIOLATION,
    keys.ACTION_CLIPPED,
    keys.GOAL_DIST,
    keys.UNSENSED_FORCE,
    keys.DONE,
    keys.TERMINATED,
    keys.TRUNCATED,
    PROGRESS,
)

# per-row entries of particular tasks, stored when the task produces them (Granular: the
# particle positions and the target pile, for Chamfer scores of predictions)
TASK_ROW_KEYS = (keys.PARTICLES, keys.GOAL_PARTICLES)

# the quantities normalisation statistics are computed for: name -> key
STAT_KEYS = {
    "action": keys.ACTION,
    "q": keys.Q,
    "qd": keys.QD,
    "tactile": keys.TACTILE,
    "ee_pos": keys.EE_POS,
    "progress": PROGRESS,
}

KINDS = ("expert", "random")
