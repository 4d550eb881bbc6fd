"""Actor and critics of discrete SAC over the 4 x 4 valve actions.

Choice: the actor is four per-wheel categoricals (one softmax of 4 per wheel from a shared trunk), so
``pi(a|s) = prod_i pi_i(a_i|s)`` and the joint entropy is the sum of the four; each critic outputs Q for all 256
joint actions (index ``u_fl + 4 u_fr + 16 u_rl + 64 u_rr``), so expectations over the policy are exact sums over
the joint distribution (the outer product of the four). Per-wheel factors keep the policy small and readable;
the joint Q keeps the interactions between wheels that decide yaw (left vs right pressure).
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.contract import N_JOINT_ACTIONS, N_VALVE_CODES, WHEELS


def mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for w in hidden:
        layers += [nn.Linear(n_in, w), nn.ReLU()]
        n_in = w
    return nn.Sequential(*layers, nn.Linear(n_in, n_out))


class Actor(nn.Module):
    """Logits ``(B, 4 wheels, 4 codes)`` from a flattened normalised state."""

    def __init__(self, n_in: int, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        self.net = mlp(n_in, hidden, len(WHEELS) * N_VALVE_CODES)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).view(-1, len(WHEELS), N_VALVE_CODES)


class Critic(nn.Module):
    """Q values of all 256 joint actions ``(B, 256)``."""

    def __init__(self, n_in: int, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        self.net = mlp(n_in, hidden, N_JOINT_ACTIONS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def joint_log_probs(logits: torch.Tensor) -> torch.Tensor:
    """Log-probabilities of all 256 joint actions ``(B, 256)`` from per-wheel logits ``(B, 4, 4)``.

    Joint index ``a0 + 4 a1 + 16 a2 + 64 a3``: wheel 0 varies fastest.
    """
    lp = torch.log_softmax(logits, dim=-1)
    joint = (lp[:, 3, :, None, None, None] + lp[:, 2, None, :, None, None] + lp[:, 1, None, None, :, None]
             + lp[:, 0, None, None, None, :])
    return joint.reshape(lp.shape[0], N_JOINT_ACTIONS)
