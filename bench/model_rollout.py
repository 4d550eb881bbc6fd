"""Model-environment throughput: env steps per second of the learned dynamics model, batched on the CPU.

Batch 1, 256 and 4096 side by side (the batch-1 rate is the per-episode loop's), with the default architecture
(4 GRU(128) modules, FC(128, 128) heads). Uses a trained model from ``data/dynamics`` when there is one, else
a freshly initialised one (the same cost). Goal (dynamics issue): >= 20k steps/s batched.
Usage: ``python bench/model_rollout.py [--steps 100] [--threads 2]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch

from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import ModelEnv
from pipeline.dynamics.model import DynamicsModel, ModelConfig


def model() -> DynamicsModel:
    folder = Path("data/dynamics")
    if (folder / "model.pt").is_file():
        from pipeline.dynamics.checkpoint import load

        return load(folder)
    return DynamicsModel(ModelConfig()).eval()


def synthetic_data(n: int = 64, t: int = 200) -> EpisodeSet:
    obs = torch.zeros(n, t, 18)
    obs[..., 0] = torch.linspace(60, 0, t)  # v
    obs[..., 1:5] = obs[..., :1] * 0.95  # wheel speeds
    obs[..., 15] = 400.0  # f_brake
    return EpisodeSet([f"e{i}" for i in range(n)], obs, torch.full((n, t, 4), 3), torch.full((n,), t))


def rate(m: DynamicsModel, data: EpisodeSet, batch: int, steps: int) -> float:
    env = ModelEnv(m, data, m.cfg.h, batch, h_max=10**9, v_eps=-1.0, seed=0)
    env.reset()
    u = torch.randint(0, 4, (batch, 4))
    env.step(u)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(u)
    return batch * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    m, data = model(), synthetic_data()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{a.threads} threads")
    rows = [(b, rate(m, data, b, a.steps if b > 1 else a.steps * 5)) for b in (1, 256, 4096)]
    print(f"{'batch':>6s} {'env steps/s':>14s} {'x batch 1':>10s}")
    for b, r in rows:
        print(f"{b:6d} {r:14,.0f} {r / rows[0][1]:10.1f}")
    best = max(r for _, r in rows)
    print(f"goal >= 20k steps/s batched: {'met' if best >= 2e4 else 'NOT met'} ({best:,.0f})")


if __name__ == "__main__":
    main()
