"""The learning test's short run (``tests/policy/test_learning.py``) over more seeds than the test asserts: the
measurement that says it is not a coin toss. Prints the fixed choices' objectives, the halfway mark the test
asserts, and per seed the trained deterministic policy's objective, distance and deviation.
Usage: ``python bench/learning_test.py [--seeds 0 1 2 3 4 5 6 7]``.
"""

from __future__ import annotations

import argparse
import platform
import time

import torch

from tests.policy.test_learning import fixed_objectives, short_run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    a = ap.parse_args()
    torch.set_num_threads(2)
    fixed = fixed_objectives()
    mark = fixed[0] + 0.5 * (max(fixed.values()) - fixed[0])
    print(f"# {platform.machine()}, torch {torch.__version__}; fixed choices' objectives {fixed}; mark {mark:.1f}")
    print("| seed | objective | distance (m) | deviation (deg) | lock-up share | above the mark | s |\n"
          "|---|---|---|---|---|---|---|")
    for seed in a.seeds:
        t0 = time.time()
        r = short_run(seed)
        print(f"| {seed} | {r['sim.objective']:.1f} | {r['sim.distance_high']:.2f} | "
              f"{r['sim.deviation_max']:.2f} | {r['sim.lockup_share']:.2f} | {r['sim.objective'] > mark} | "
              f"{time.time() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
