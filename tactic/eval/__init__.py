"""Closed-loop evaluation: episodes, the paper's metrics, suites, reports and resumable runs.

- :mod:`tactic.eval.runner`: one episode of a controller on a task, episode jobs, serial or
  worker-process runs
- :mod:`tactic.eval.metrics`: SR, TTC, FV, jerk and their summaries
- :mod:`tactic.eval.suites`: the registered experiment suites (``SUITES``) and their report
- :mod:`tactic.eval.experiment`: a whole ``tactic eval`` run (jobs, resume, summary files)
- :mod:`tactic.eval.provenance`: what determines an episode, recorded with it
- :mod:`tactic.eval.report`: tables, CSV/JSON, plots and videos
- :mod:`tactic.eval.files`: atomic result files
- :mod:`tactic.eval.pool`: worker processes that stop with their parent
"""
