"""What the four valve codes can do at 40 km/h: the paper's slip rule, its thresholds varied and the slip
extrapolated ahead (``RuleController(thresholds, anticipation)``), on the policy stage's simulator check.

The policy issue asks the learned policy to beat ``rule`` and ``no_control`` on the braking distance on all three
in-distribution surfaces. This grid says how much room that target leaves and at what cost: which variants beat
both on every surface, how straight they stop on split friction, and where the contract's reward (what SAC
maximises) puts its best variants. Usage: ``python bench/rule_family.py [--seeds 1 2]``.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import time

from pipeline.policy.check import SimCheck, target
from pipeline.sim.controllers import RuleController, make_controller
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode

LOWS, BANDS_LOW, BANDS_HIGH = (0.02, 0.03, 0.05, 0.08), (0.08, 0.1, 0.12, 0.14, 0.16), (0.15, 0.18, 0.2, 0.22, 0.25)
ANTICIPATION = (0.0, 0.5, 1.0, 1.5)
SURFACES = ("high", "low", "split")


def row(name: str, r: dict[str, float]) -> str:
    d = " / ".join(f"{r[f'sim.distance_{s}']:.2f}" for s in SURFACES)
    return f"| {name} | {d} | {r['sim.deviation_max']:.1f} | {r['sim.return']:.1f} | {r['sim.score']:.2f} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="noise seeds per surface (stage: 1 2)")
    a = ap.parse_args()
    check = SimCheck(seeds=tuple(a.seeds))
    ideal = {s: make_episode(n, check.speed_kmh, seed=a.seeds[0]).ideal_distance_m()
             for s, n in zip(SURFACES, IN_DISTRIBUTION, strict=True)}
    t0 = time.time()
    base = {n: check.run(make_controller(n)) for n in ("rule", "no_control", "abs")}
    grid = {}
    for t1, t2, t3, k in itertools.product(LOWS, BANDS_LOW, BANDS_HIGH, ANTICIPATION):
        if t1 < t2 < t3:
            grid[(t1, t2, t3, k)] = check.run(RuleController((t1, t2, t3), k))
    head = ("| controller | distance high / low / split (m) | max deviation (deg) | car return | score |\n"
            "|---|---|---|---|---|")
    print(f"# {platform.processor() or platform.machine()}, {check.speed_kmh:g} km/h, seeds {a.seeds}, "
          f"{len(grid)} variants in {time.time() - t0:.0f} s; friction-limit distances "
          + " / ".join(f"{ideal[s]:.2f}" for s in SURFACES) + " m")
    print(head)
    for n, r in base.items():
        print(row(n, r))

    beat = {v: r for v, r in grid.items() if target({**base, "variant": r}, "variant")["target.met"]}
    print(f"\n## {len(beat)} of {len(grid)} variants beat rule and no_control on all three distances "
          "(thresholds t1, t2, t3; anticipation in steps)")
    print(head)
    for v, r in sorted(beat.items(), key=lambda vr: vr[1]["sim.distance_high"])[:8]:
        print(row(str(v), r))
    for title, key in (("shortest high-friction stop", lambda vr: vr[1]["sim.distance_high"]),
                       ("straightest split-friction stop", lambda vr: vr[1]["sim.deviation_max"]),
                       ("best contract return (what SAC maximises)", lambda vr: -vr[1]["sim.return"]),
                       ("best check score", lambda vr: vr[1]["sim.score"])):
        print(f"\n## {title}\n{head}")
        for v, r in sorted(grid.items(), key=key)[:3]:
            print(row(str(v), r))


if __name__ == "__main__":
    main()
