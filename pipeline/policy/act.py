"""The trained policy as the car's controller: ``act(window) -> valve codes``, and the simulator adapter."""

from __future__ import annotations

import numpy as np
import torch

from pipeline.contract import N_VALVE_CODES
from pipeline.policy.decisions import check_kind, valve_codes
from pipeline.policy.features import state_features
from pipeline.policy.nets import Actor
from pipeline.sim.controllers.base import Controller


class Policy:
    """A deterministic braking policy over the h-step window of observations (contract units).

    ``decisions`` says what the actor's four choices per wheel mean (``decisions.py``): the valve codes
    themselves (``valve``, the paper's) or slip targets that the window's inner loop turns into codes (``slip``).
    """

    def __init__(self, actor: Actor, obs_mean: torch.Tensor, obs_std: torch.Tensor, h: int,
                 decisions: str = "valve") -> None:
        self.actor, self.obs_mean, self.obs_std, self.h = actor.eval(), obs_mean, obs_std, h
        self.decisions = check_kind(decisions)

    def state(self, window: torch.Tensor) -> torch.Tensor:
        """The network input (``features.py``): the normalised window and the slip per step and wheel."""
        return state_features(window, self.obs_mean, self.obs_std)

    def codes(self, window: torch.Tensor, choice: torch.Tensor) -> torch.Tensor:
        """Valve codes ``(B, 4)`` that the choices ``(B, 4)`` mean for windows ``(B, h, 18)``."""
        return valve_codes(self.decisions, window, choice)

    def code_scores(self, window: torch.Tensor) -> torch.Tensor:
        """``(B, 4, 4)`` per wheel and valve code, whose argmax is the command: the actor's logits for ``valve``
        decisions, the one-hot of the inner loop's code for ``slip`` (what the deployment exports compute)."""
        logits = self.actor(self.state(window))
        if self.decisions == "valve":
            return logits
        return torch.nn.functional.one_hot(self.codes(window, logits.argmax(-1)), N_VALVE_CODES).to(logits.dtype)

    @torch.no_grad()
    def act(self, window: np.ndarray | torch.Tensor) -> np.ndarray:
        """Valve codes ``(B, 4)`` for windows ``(B, h, 18)``: per wheel the most likely choice, as codes."""
        w = torch.as_tensor(np.asarray(window, dtype=np.float32))
        return self.code_scores(w).argmax(-1).numpy().astype(np.int64)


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
