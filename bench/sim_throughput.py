"""Simulator throughput: control steps per second, batched (numba kernel) vs a naive per-episode Python loop.

Both run the same model (``kernel.advance`` compiled, and ``kernel.advance.py_func``: the identical code in the
Python interpreter, one episode at a time). Prints one table and the ratios, measured side by side in one run.
Usage: ``python bench/sim_throughput.py [--steps N]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from pipeline.sim.scenarios import make_episode
from pipeline.sim.simulator import BrakingSim

SCENARIOS = ("high_adhesion_straight", "low_adhesion_straight", "split_friction_straight")


def specs(n: int):
    return [make_episode(SCENARIOS[i % 3], 100.0, seed=i, t_brake_s=0.1) for i in range(n)]


def rate(batch: int, steps: int, jit: bool = True) -> float:
    """Control steps (20 ms, 20 physics steps each) per second at a batch size, after one warm-up step."""
    sim = BrakingSim(jit=jit)
    sim.reset(specs(batch))
    rng = np.random.default_rng(0)
    u = rng.integers(0, 4, (steps + 1, batch, 4))
    sim.step(u[0])
    t0 = time.perf_counter()
    for k in range(1, steps + 1):
        sim.step(u[k])
    return batch * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200, help="control steps per measurement (default 200)")
    a = ap.parse_args()
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    naive = rate(1, 3, jit=False)
    rows = [("naive Python loop (1 episode)", 1, naive)]
    for b in (1, 64, 1024):
        rows.append((f"batched numba kernel B={b}", b, rate(b, a.steps if b < 1024 else max(a.steps // 4, 20))))
    print(f"{'':34s} {'control steps/s':>16s} {'physics steps/s':>16s} {'x naive':>9s}")
    for name, _, r in rows:
        print(f"{name:34s} {r:16,.0f} {20 * r:16,.0f} {r / naive:9.1f}")
    best = max(r for _, _, r in rows)
    print(f"goal >= 100k control steps/s batched: {'met' if best >= 1e5 else 'NOT met'} ({best:,.0f})")


if __name__ == "__main__":
    main()
