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
    obs, running = env.run(env.reset(), act, env.h_max)
    r = reward_terms(obs.flatten(0, 1), steering_ratio, wheelbase_m)
    out = {f"model.{k}": float(torch.where(running, r[k].view(running.shape), 0.0).sum(1).mean()) for k in TERMS}
    out["model.length"] = float(running.sum(1).float().mean())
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
