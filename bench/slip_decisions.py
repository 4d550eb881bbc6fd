"""What each meaning of a slip decision does on its own: fixed choices through the inner loop
(``pipeline/policy/decisions.py``) on the policy stage's simulator check (40 km/h, three straights), beside
``abs``, ``rule`` and ``no_control``: the room a learned choice has, and what it must learn (yaw on split friction),
for both slip kinds: ``slip`` and ``slip_yaw`` (the same with the yaw guard).
Usage: ``python bench/slip_decisions.py [--seeds 1 2]``.
"""

from __future__ import annotations

import argparse
import platform

from pipeline.policy.act import FixedChoices, PolicyController
from pipeline.policy.check import SimCheck
from pipeline.policy.decisions import describe
from pipeline.sim.controllers import make_controller

FIXED = {"select-low": (0, 0, 0, 0), "target 0.06": (1, 1, 1, 1), "target 0.10": (2, 2, 2, 2),
         "target 0.14": (3, 3, 3, 3), "select-low front, 0.10 rear": (0, 0, 2, 2),
         "0.10 front, select-low rear": (2, 2, 0, 0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="noise seeds per surface (stage: 1 2)")
    a = ap.parse_args()
    check = SimCheck(seeds=tuple(a.seeds))
    print(f"# {platform.machine()}, 40 km/h, seeds {a.seeds}; choices {describe('slip')['choices']}")
    print("| controller | distance high / low / split (m) | max deviation (deg) | lock-up share |\n|---|---|---|---|")
    runs = {n: check.run(make_controller(n)) for n in ("abs", "rule", "no_control")}
    for kind in ("slip", "slip_yaw"):  # without and with the yaw guard
        runs |= {f"{kind}: {n}": check.run(PolicyController(FixedChoices(c, kind))) for n, c in FIXED.items()}
    for n, r in runs.items():
        d = " / ".join(f"{r[f'sim.distance_{s}']:.2f}" for s in ("high", "low", "split"))
        print(f"| {n} | {d} | {r['sim.deviation_max']:.1f} | {r['sim.lockup_share']:.2f} |")


if __name__ == "__main__":
    main()
