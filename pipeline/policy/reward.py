"""The data contract's reward on torch tensors (same formula as ``pipeline.contract.reward_terms``)."""

from __future__ import annotations

import torch

from pipeline.contract import DT_CONTROL, KMH_PER_MS, OBS_CHANNELS, REWARD_BETAS, SLIP_BAND, WHEEL_SPEED_CHANNELS
from pipeline.dynamics.env import BRAKING_N

I_V, I_YAW, I_STEER, I_FB = (OBS_CHANNELS.index(c) for c in ("v", "yaw_rate", "steer", "f_brake"))
ONSET_N = BRAKING_N  #: pedal force (N) from which the heading error is integrated (a brake application)
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]


def slip(obs: torch.Tensor, v_eps_kmh: float = 1.0) -> torch.Tensor:
    """Slip ratio ``1 - w_i / v`` per wheel ``(..., 4)`` of observations ``(..., 18)``; 0 where ``v <= v_eps_kmh``
    (``pipeline.contract.slip_ratio`` on tensors)."""
    v = obs[..., I_V:I_V + 1]
    moving = v > v_eps_kmh
    return torch.where(moving, 1.0 - obs[..., I_W] / torch.where(moving, v, torch.ones_like(v)), torch.zeros_like(v))


def yaw_error(obs: torch.Tensor, steering_ratio: float, wheelbase_m: float) -> torch.Tensor:
    """Measured minus kinematically expected yaw rate (rad/s) of observations ``(B, 18)``."""
    yaw_exp = (obs[:, I_V] / KMH_PER_MS) * torch.tan(obs[:, I_STEER] / steering_ratio) / wheelbase_m
    return obs[:, I_YAW] - yaw_exp


class Heading:
    """The default profile's heading term beside the contract's reward (data contract, "Reward"; the paper's
    reward is logged beside it): ``-weight * max(0, |psi| - tolerance)`` per step, ``psi`` (rad) the heading error
    integrated while
    the driver brakes, ``sum (yaw_rate - yaw_rate_exp) * dt`` (0 while the pedal force is below ``ONSET_N``) —
    the braking deviation the evaluation gates on.
    The contract's yaw-rate term alone prices a 1.5 deg drift far below one metre of stopping distance
    (``bench/RESULTS.md``), so an optimiser of it spins the car on split friction; a linear heading cost small
    enough not to cripple the stop still trades 3-4 deg for distance, so the term is a hinge: free within the
    tolerance (room the split-friction stop uses), steep beyond it (the 1.5 deg gate is a constraint, not a
    price)."""

    def __init__(self, n: int, weight: float, steering_ratio: float, wheelbase_m: float, device: str = "cpu",
                 dt: float = DT_CONTROL, tolerance_rad: float = 0.0) -> None:
        self.psi = torch.zeros(n, device=device)
        self.weight, self.steering_ratio, self.wheelbase_m, self.dt = weight, steering_ratio, wheelbase_m, dt
        self.tolerance = tolerance_rad

    def step(self, obs_next: torch.Tensor) -> torch.Tensor:
        """Advance by one step with the observations after it ``(B, 18)``; the term ``(B,)`` (<= 0)."""
        braking = obs_next[:, I_FB] >= ONSET_N
        psi = self.psi + yaw_error(obs_next, self.steering_ratio, self.wheelbase_m) * self.dt
        self.psi = torch.where(braking, psi, torch.zeros_like(psi))
        return -self.weight * (self.psi.abs() - self.tolerance).clamp_min(0.0)

    def reset(self, idx: torch.Tensor) -> None:
        """Episodes ``idx`` start again (heading error 0)."""
        self.psi[idx] = 0.0


def reward_terms(obs_next: torch.Tensor, steering_ratio: float, wheelbase_m: float,
                 betas: tuple[float, float, float] = REWARD_BETAS, v_eps_kmh: float = 1.0,
                 band: tuple[float, float] = SLIP_BAND) -> dict[str, torch.Tensor]:
    """Speed, yaw and slip-band terms and their sum for next observations ``(B, 18)`` (contract units); ``band``
    the slip band (the contract's by default)."""
    b1, b2, b3 = betas
    v = obs_next[:, I_V]
    eta = slip(obs_next, v_eps_kmh)
    lo, hi = band
    outside = ((eta < lo) | (eta > hi)).sum(-1).float()
    yaw_err = yaw_error(obs_next, steering_ratio, wheelbase_m)
    terms = {"speed": -b1 * v, "yaw": -b2 * yaw_err.abs(), "slip": -b3 * outside}
    terms["total"] = terms["speed"] + terms["yaw"] + terms["slip"]
    return terms
