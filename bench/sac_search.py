"""A small search over SAC settings on Ray Tune, each trial an MLflow run of experiment ``reinvbc-search``
(``pipeline/policy/search.py``): the grid ``lr`` x ``target_entropy_fraction`` (6 trials) trained in the learned
model of ``data/dynamics`` from the stage's recipe, each check window's ABS bar on the simulated car reported to
Tune; prints the trials best first, with the wall time.

Usage: ``python bench/sac_search.py [--ray ADDRESS] [--iterations 1000] [--eval-every 250] [--nodes 2]``; without
``--ray`` it starts a cluster of ``--nodes`` one-CPU nodes on this machine (``pipeline/localray.py``, root).
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ray", metavar="ADDRESS", help="a running cluster (default: start one here)")
    ap.add_argument("--nodes", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=1000)
    ap.add_argument("--eval-every", type=int, default=250)
    a = ap.parse_args()
    if not a.ray:
        from pipeline.localray import LocalCluster

        with tempfile.TemporaryDirectory() as tmp, LocalCluster(tmp, nodes=a.nodes, cpus=1) as c:
            sys.exit(subprocess.run([*c.prefix, sys.executable, __file__, "--ray", c.address, "--iterations",
                                     str(a.iterations), "--eval-every", str(a.eval_every)], cwd=ROOT,
                                    env=c.env).returncode)
    from pipeline.policy.search import METRIC, search

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as storage:
        table = search(a.ray, storage, iterations=a.iterations, eval_every=a.eval_every)
    wall = time.perf_counter() - t0
    cols = [c for c in table.columns if c.startswith("config/")]
    print(f"## SAC settings on Ray Tune ({len(table)} trials, {a.iterations} iterations each, {wall:.0f} s), "
          f"{platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')}")
    print("| " + " | ".join(c.removeprefix("config/") for c in cols) + f" | best {METRIC} | at iteration | "
          "sim_score | model_total |\n|" + "---|" * (len(cols) + 4))
    for _, r in table.iterrows():
        print("| " + " | ".join(f"{r[c]:g}" for c in cols) + f" | {r[METRIC]:.3f} | {int(r['iteration'])} | "
              f"{r['sim_score']:.3f} | {r['model_total']:.1f} |")


if __name__ == "__main__":
    main()
