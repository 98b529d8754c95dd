"""How often does Bed Bathing make the arm touch the bed or the person on the way?

For every seed's layout, the straight joint-space line from the start posture to each wipe
point's IK solution is checked for contact between the arm's links (the sponge tool
excluded) and the person or the bed (mattress, rail), as ``scripts/maze_stats.py`` checks the
Maze's straight line. ``--unfiltered`` draws the layouts without the task's ``blocked_reach``
filter (which keeps only layouts whose reach to the first point runs into the rail), to show
how often that happens by itself.

    python scripts/bed_bathing_stats.py --seeds 50 [--unfiltered]

Prints JSON: per reach (seeds x wipe points) and per layout, the fractions touching the
person, the bed, either; and layout statistics.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--unfiltered", action="store_true", help="layouts without blocked_reach")
    args = p.parse_args()
    from tactic.envs import make

    env = make("bed-bathing", seed=0, images=False, blocked_reach=not args.unfiltered)
    person, bed, first_bed, any_layout, draws, rails, wipe_contact = [], [], [], [], [], [], []
    for seed in range(args.seeds):
        env.set_seed(seed)
        env.reset()
        hits = [env.straight_reach_contacts(k) for k in range(len(env.wipe_q))]
        person += [h["person"] for h in hits]
        bed += [h["bed"] for h in hits]
        first_bed.append(hits[0]["bed"])
        any_layout.append(any(h["person"] or h["bed"] for h in hits))
        draws.append(env.layout["attempt"] + 1)
        rails.append(env.layout["rail_height"] + env.layout["mattress_z"])
        # links (not the tool) touching the person at the wipe poses themselves
        wipe_contact.append(
            np.mean([env.line_contacts(q, q, n_points=1)["person"] for q in env.wipe_q])
        )
    person, bed = np.asarray(person), np.asarray(bed)
    cmd = f"python scripts/bed_bathing_stats.py --seeds {args.seeds}"
    print(
        json.dumps(
            {
                "seeds": args.seeds,
                "blocked_reach": not args.unfiltered,
                "reaches": int(person.size),
                "reach_touches_person": float(person.mean()),
                "reach_touches_bed": float(bed.mean()),
                "reach_touches_either": float((person | bed).mean()),
                "first_reach_touches_bed": float(np.mean(first_bed)),
                "layout_with_a_touching_reach": float(np.mean(any_layout)),
                "links_touch_person_at_wipe_poses": float(np.mean(wipe_contact)),
                "draws_per_layout_mean": float(np.mean(draws)),
                "rail_top_above_base_m_mean": float(np.mean(rails)),
                "command": cmd + (" --unfiltered" if args.unfiltered else ""),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
