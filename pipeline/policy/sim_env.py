"""The simulator behind the model environment's interface, for reference runs of the same SAC loop.

``train_policy`` only needs ``b``, ``h``, ``device``, ``steps``, ``reset(idx)`` and ``step(u)``; this adapter gives
it the simulated car (true dynamics) instead of the learned model. It answers "how far does SAC get with a
perfect model in the same budget?" — the upper reference for the model-based run (``bench/sac_reference.py``).
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.sim.env import BrakingBatch, default_sampler
from pipeline.sim.scenarios import IN_DISTRIBUTION


class SimWindowEnv:
    """``batch`` simulated stops at ``speed_kmh`` on the in-distribution scenarios, h-step windows as tensors."""

    def __init__(self, batch: int, h: int, h_max: int, seed: int = 0, speed_kmh: tuple[float, float] = (40.0, 40.0),
                 scenarios: tuple[str, ...] = IN_DISTRIBUTION) -> None:
        self.core = BrakingBatch(batch, h, default_sampler(scenarios, speed_kmh), None, h_max + h, 1.0)
        self.rng = np.random.default_rng(seed)
        self.b, self.h, self.device = batch, h, "cpu"

    def reset(self, idx: torch.Tensor | None = None) -> torch.Tensor:
        if idx is None:
            self.core.reset_all(self.rng)
        else:
            self.core.reset_rows(idx.numpy(), self.rng)
        self.steps = torch.as_tensor(self.core.steps)
        return torch.as_tensor(self.core.window.copy())

    def step(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        window, _, term, trunc, _ = self.core.step(u.numpy())
        self.steps = torch.as_tensor(self.core.steps)
        return torch.as_tensor(window), torch.as_tensor(term), torch.as_tensor(trunc)
