"""Check policy folders against the ABS bar (``pipeline/evaluate/bar.py``) on the simulated car.

Runs the in-distribution suite (40 km/h, three straights) and the out-of-distribution suite (the paper's seven
scenarios) with ``--repetitions`` noise seeds each (the evaluation stage's seeds), for every policy folder given
and ``abs``, ``rule`` and ``no_control`` beside them; prints one table per policy and suite and the verdict.
Usage: ``python bench/abs_bar.py DIR/policy [DIR2/policy ...] [--repetitions 5] [--seed 21]``.
"""

from __future__ import annotations

import argparse
import platform
import time

from pipeline.evaluate.bar import Bar, markdown
from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST, run_suite
from pipeline.policy import checkpoint
from pipeline.policy.act import PolicyController
from pipeline.sim.controllers import make_controller

BASELINES = ("abs", "rule", "no_control")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", help="policy folders (policy.pt + config.json)")
    ap.add_argument("--repetitions", type=int, default=5)
    ap.add_argument("--seed", type=int, default=21, help="suite seed (the evaluation stage's: 21)")
    a = ap.parse_args()
    bar = Bar()
    print(f"# {platform.machine()}, repetitions {a.repetitions}, seed {a.seed}")
    base = {n: {s.name: run_suite(s, {n: make_controller(n)}, a.repetitions, a.seed).results
                for s in (IN_DIST, OUT_OF_DIST)} for n in BASELINES}
    verdicts = []
    for folder in a.policies:
        t0 = time.time()
        ctl = PolicyController(checkpoint.load(folder))
        runs = {}
        for s in (IN_DIST, OUT_OF_DIST):
            res = run_suite(s, {"policy": ctl}, a.repetitions, a.seed).results
            runs[s.name] = {sc: {**res[sc], **{n: base[n][s.name][sc][n] for n in BASELINES}} for sc in res}
        v = bar.verdict(runs[IN_DIST.name], runs[OUT_OF_DIST.name])
        verdicts.append((folder, v))
        for name, r in runs.items():
            print(f"\n## {folder}: {name} ({time.time() - t0:.0f} s)\n")
            print(markdown(r, ("policy", *BASELINES), bar))
        print(f"\nverdict {folder}: {v}")
    print("\n| policy | in distribution | out of distribution | out of distribution, vs abs (proposed) | met "
          "| stretch |\n|---|---|---|---|---|---|")
    for folder, v in verdicts:
        print(f"| {folder} | {v['in_distribution']} | {v['out_of_distribution']} | {v['out_of_distribution_vs_ref']} "
              f"| {v['met']} | {v['stretch']} |")


if __name__ == "__main__":
    main()
