"""How the learned model scores fixed controllers: the same start windows, each controller's episode return and
reward terms in the model. Set next to the simulator's scores it shows whether the model ranks controllers as
the car does — the premise of training a policy inside it.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from pipeline.dynamics.env import ModelEnv
from pipeline.policy.reward import reward_terms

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
