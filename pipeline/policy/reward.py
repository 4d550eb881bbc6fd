"""The data contract's reward on torch tensors (same formula as ``pipeline.contract.reward_terms``)."""

from __future__ import annotations

import torch

from pipeline.contract import KMH_PER_MS, OBS_CHANNELS, REWARD_BETAS, SLIP_BAND, WHEEL_SPEED_CHANNELS

I_V, I_YAW, I_STEER = (OBS_CHANNELS.index(c) for c in ("v", "yaw_rate", "steer"))
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]


def slip(obs: torch.Tensor, v_eps_kmh: float = 1.0) -> torch.Tensor:
    """Slip ratio ``1 - w_i / v`` per wheel ``(..., 4)`` of observations ``(..., 18)``; 0 where ``v <= v_eps_kmh``
    (``pipeline.contract.slip_ratio`` on tensors)."""
    v = obs[..., I_V:I_V + 1]
    moving = v > v_eps_kmh
    return torch.where(moving, 1.0 - obs[..., I_W] / torch.where(moving, v, torch.ones_like(v)), torch.zeros_like(v))


def reward_terms(obs_next: torch.Tensor, steering_ratio: float, wheelbase_m: float,
                 betas: tuple[float, float, float] = REWARD_BETAS, v_eps_kmh: float = 1.0) -> dict[str, torch.Tensor]:
    """Speed, yaw and slip-band terms and their sum for next observations ``(B, 18)`` (contract units)."""
    b1, b2, b3 = betas
    v = obs_next[:, I_V]
    eta = slip(obs_next, v_eps_kmh)
    lo, hi = SLIP_BAND
    outside = ((eta < lo) | (eta > hi)).sum(-1).float()
    yaw_exp = (v / KMH_PER_MS) * torch.tan(obs_next[:, I_STEER] / steering_ratio) / wheelbase_m
    terms = {"speed": -b1 * v, "yaw": -b2 * (obs_next[:, I_YAW] - yaw_exp).abs(), "slip": -b3 * outside}
    terms["total"] = terms["speed"] + terms["yaw"] + terms["slip"]
    return terms
