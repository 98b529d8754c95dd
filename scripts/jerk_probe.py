"""Where a planner's jerk comes from: jerk of the executed commands on steps around a change of
the active-contact set (a taxel crossing f_min) or with a contact above F_safe, against the
other steps. One JSON line per seed (rad/s^3):

    OMP_NUM_THREADS=1 python scripts/jerk_probe.py tactic-k 4     # controller, seeds 0..3
"""

import json
import sys

import numpy as np
import torch

from tactic import keys
from tactic.envs import make
from tactic.planners.controller import make_controller

torch.set_num_threads(1)

name = sys.argv[1] if len(sys.argv) > 1 else "tactic-k"
rows = []
for seed in range(int(sys.argv[2]) if len(sys.argv) > 2 else 4):
    env = make("maze", seed=seed, images=False)
    ctrl = make_controller(name, task=env.task)
    env.set_seed(seed)
    td = env.reset()
    ctrl.reset()
    acts, nact, nviol, proj = [], [], [], []
    for _ in range(800):
        td = ctrl(td)
        st = ctrl.mppi.stats
        acts.append(td.get(keys.ACTION).double().numpy().copy())
        nact.append(st.get("n_active", 0))
        nviol.append(st.get("n_violating", 0))
        proj.append(st.get("qp_modified", 0))
        td = env.step(td)["next"]
        if td.get(keys.DONE).item():
            break
    a = np.stack(acts)
    dt = 0.025
    j = np.linalg.norm(np.diff(a, n=2, axis=0), axis=1) / dt**2  # jerk at t = 1..T-2
    na = np.array(nact)
    nv = np.array(nviol)
    change = (na[1:-1] != na[:-2]) | (na[2:] != na[1:-1])  # active set changed around t
    viol = nv[1:-1] > 0
    rows.append(
        dict(
            seed=seed,
            T=len(a),
            jerk=float(j.mean()),
            frac_change=float(change.mean()),
            jerk_change=float(j[change].mean()) if change.any() else None,
            jerk_nochange=float(j[~change].mean()) if (~change).any() else None,
            frac_viol=float(viol.mean()),
            jerk_viol=float(j[viol].mean()) if viol.any() else None,
            jerk_noviol_nochange=float(j[~viol & ~change].mean())
            if (~viol & ~change).any()
            else None,
            share_jerk_on_change=float(j[change].sum() / j.sum()),
        )
    )
    print(json.dumps(rows[-1]), flush=True)
