"""Timing benchmarks behind ``tactic bench``; each returns a JSON-ready dict.

Figures are medians over repeats (milliseconds unless a key says otherwise), measured on
whatever machine runs them; :func:`machine` describes it. :func:`median_ms` is the one timer
used by every benchmark, and :func:`timed` the one stamp used inside library code.

Modules (imported on demand; this package itself only loads the timer):

- :mod:`tactic.bench.timing`: ``machine``, ``median_ms``, ``device_sync``, ``timed``
- :mod:`tactic.bench.kinematics`: ``tactic bench kinematics`` (batched FK, taxel Jacobians)
- :mod:`tactic.bench.env`: ``tactic bench env`` (environment step with and without images)
- :mod:`tactic.bench.proximity`: the proximity mask on a ray-cast synthetic scene
- :mod:`tactic.bench.planner`: ``tactic bench planner`` / ``controller`` (planning step,
  peers, full control steps)
- :mod:`tactic.bench.world_model`: encoder, rollout and training speed of the world model
- :mod:`tactic.bench.data`: collection and loader throughput
"""

from tactic.bench.timing import device_sync, machine, median_ms, timed

__all__ = ["device_sync", "machine", "median_ms", "timed"]
