"""Braking figures of the simulator's controllers on the paper's scenarios (means over seeds), as a markdown
table: distance, stopping efficiency, deviation, lock time, and the contract's reward summed over the stop (the
objective the policy is trained on, on the measured observations). Not a speed benchmark: the physics reference that
later stages compare against. Usage: ``python bench/sim_baselines.py [--seeds 5]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from pipeline.policy.check import episode_return
from pipeline.sim.controllers import CONTROLLERS, make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import CATALOGUE, IN_DISTRIBUTION, IN_DISTRIBUTION_SPEED_KMH, make_episode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args()
    cases = [(n, IN_DISTRIBUTION_SPEED_KMH) for n in IN_DISTRIBUTION] + [(n, s.ood_speed_kmh)
                                                                          for n, s in CATALOGUE.items()]
    print("| scenario | km/h | ideal m | controller | distance m | efficiency | deviation deg | lock s | return |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, speed in cases:
        specs = [make_episode(name, speed, seed=s) for s in range(a.seeds)]
        for c in CONTROLLERS:
            trace = run_episodes(specs, make_controller(c))
            ms = trace.all_metrics()
            ret = np.mean([episode_return(trace, i) for i in range(len(specs))])
            d, e, dev, lock = (np.mean([getattr(m, f) for m in ms]) for f in ("distance_m", "stopping_efficiency",
                                                                            "deviation_deg", "lock_time_s"))
            print(f"| {name} | {speed:.0f} | {specs[0].ideal_distance_m():.1f} | {c} | {d:.1f} | {e:.2f} | "
                  f"{dev:.2f} | {lock:.2f} | {ret:.0f} |")


if __name__ == "__main__":
    main()
