"""The trained policy as the car's controller: ``act(window) -> valve codes``, and the simulator adapter."""

from __future__ import annotations

import numpy as np
import torch

from pipeline.policy.features import state_features
from pipeline.policy.nets import Actor
from pipeline.sim.controllers.base import Controller


class Policy:
    """A deterministic braking policy over the h-step window of observations (contract units)."""

    def __init__(self, actor: Actor, obs_mean: torch.Tensor, obs_std: torch.Tensor, h: int) -> None:
        self.actor, self.obs_mean, self.obs_std, self.h = actor.eval(), obs_mean, obs_std, h

    def state(self, window: torch.Tensor) -> torch.Tensor:
        """The network input (``features.py``): the normalised window and the slip per step and wheel."""
        return state_features(window, self.obs_mean, self.obs_std)

    @torch.no_grad()
    def act(self, window: np.ndarray | torch.Tensor) -> np.ndarray:
        """Valve codes ``(B, 4)`` for windows ``(B, h, 18)``: per wheel the most likely code."""
        w = torch.as_tensor(np.asarray(window, dtype=np.float32))
        return self.actor(self.state(w)).argmax(-1).numpy().astype(np.int64)


class PolicyController(Controller):
    """Runs a :class:`Policy` on the simulator's measured 50 Hz observations (keeps the h-step window)."""

    name = "policy"

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def reset(self, seeds: np.ndarray) -> None:
        super().reset(seeds)
        self.window: np.ndarray | None = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.window is None:
            self.window = np.repeat(obs[:, None].astype(np.float32), self.policy.h, axis=1)
        else:
            self.window = np.concatenate([self.window[:, 1:], obs[:, None].astype(np.float32)], axis=1)
        return self.policy.act(self.window)
