"""How the learned model scores fixed controllers: the same start windows, each controller's episode return and
reward terms in the model. Set next to the simulator's scores it shows whether the model ranks controllers as
the car does — the premise of training a policy inside it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from pipeline.dynamics.env import ModelEnv
from pipeline.policy.reward import reward_terms
from pipeline.sim.controllers import Controller

TERMS = ("speed", "yaw", "slip", "total")


def model_returns(env: ModelEnv, act: Callable[[torch.Tensor], torch.Tensor], steering_ratio: float,
                  wheelbase_m: float, seed: int = 0) -> dict[str, float]:
    """Mean per-episode reward terms (``model.speed`` ... ``model.total``) and length of one batch of episodes
    from start windows drawn with ``seed``; ``act(window (B, h, 18)) -> codes (B, 4)``."""
    env.gen.manual_seed(seed)
    window = env.reset()
    alive = torch.ones(env.b, dtype=torch.bool, device=env.device)
    sums = {k: torch.zeros(env.b, device=env.device) for k in TERMS}
    length = torch.zeros(env.b, device=env.device)
    for _ in range(env.h_max):
        window, term, trunc = env.step(act(window))
        r = reward_terms(window[:, -1], steering_ratio, wheelbase_m)
        for k in TERMS:
            sums[k] += torch.where(alive, r[k], 0.0)
        length += alive.float()
        alive &= ~(term | trunc)
        if not alive.any():
            break
    out = {f"model.{k}": float(v.mean()) for k, v in sums.items()}
    out["model.length"] = float(length.mean())
    return out


def controller_act(controller: Controller) -> Callable[[torch.Tensor], torch.Tensor]:
    """A simulator controller acting on the newest observation of the model's windows (reset on first use, one
    seed per row)."""

    def act(window: torch.Tensor) -> torch.Tensor:
        obs = window[:, -1].cpu().numpy()
        if len(getattr(controller, "seeds", ())) != len(obs):
            controller.reset(np.arange(len(obs), dtype=np.uint64))
        return torch.as_tensor(controller.act(obs), device=window.device)

    return act
