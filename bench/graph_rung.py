"""The simplest rung of the physics graph (``pipeline/evaluate/rung.py``): its equations with the simulated car's
own parameters, fed the car's true pressures, rolled from the brake onset; their stopping distance over the car's.

Per controller and in-distribution surface (40 km/h, ``--seeds`` runs): the graph's distance over the car's.
Usage: ``python bench/graph_rung.py [--substeps 5] [--no-pitch] [--coupled] [--planar] [--seeds 3]``.
"""

from __future__ import annotations

import argparse
import platform

import numpy as np
import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.evaluate.rung import distance_ratio, true_graph, world_row
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode, scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--substeps", type=int, default=5)
    ap.add_argument("--no-pitch", action="store_true")
    ap.add_argument("--coupled", action="store_true", help="the body gets the tyre force at the wheels' new speeds")
    ap.add_argument("--planar", action="store_true", help="the body in the plane (slides and spins)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--controllers", nargs="+", default=["rule", "random", "abs"])
    a = ap.parse_args()
    torch.set_num_threads(1)
    ph = true_graph(a.substeps, not a.no_pitch, a.coupled, a.planar)
    print(f"# {platform.machine()} {platform.processor() or ''}; substeps {a.substeps}, pitch {not a.no_pitch}, "
          f"coupled {a.coupled}, planar {a.planar}; runs seeds 0..{a.seeds - 1} at 40 km/h")
    print("| controller | " + " | ".join(scenario(n).surface for n in IN_DISTRIBUTION) + " |")
    print("|---|" + "---|" * len(IN_DISTRIBUTION))
    for ctrl in a.controllers:
        cells = []
        for name in IN_DISTRIBUTION:
            tr = run_episodes([make_episode(name, 40.0, seed=s) for s in range(a.seeds)], make_controller(ctrl))
            r = [distance_ratio(ph, tr.truth[b, :tr.n_frames[b]:2, :len(OBS_CHANNELS)],
                                world_row(scenario(name).surface)) for b in range(a.seeds)]
            cells.append(f"{np.mean(r):.3f} ({min(r):.3f}-{max(r):.3f})")
        print(f"| {ctrl} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
