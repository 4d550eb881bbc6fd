"""Actor and critics of discrete SAC over the 4 x 4 valve actions.

Choice: the actor is four per-wheel categoricals (one softmax of 4 per wheel from a shared trunk), so
``pi(a|s) = prod_i pi_i(a_i|s)`` and the joint entropy is the sum of the four; each critic gives Q for all 256
joint actions (index ``u_fl + 4 u_fr + 16 u_rl + 64 u_rr``), so expectations over the policy are exact sums over
the joint distribution (the outer product of the four). Per-wheel factors keep the policy small and readable.

The joint Q is parameterised to second order: ``Q(s, a) = sum_i q_i(s, a_i) + sum_{i<j} q_ij(s, a_i, a_j)``
(4 x 4 unary + 6 x 16 pairwise outputs). Every pair of wheels interacts — left vs right pressure decides yaw,
front vs rear the load transfer — but one stored transition now trains the ten terms its joint action is made
of, which every other joint action shares, instead of one of 256 unrelated outputs (with 256 free outputs the
critic had learned next to nothing after the ~10^4 updates a CPU budget allows).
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


PAIRS: tuple[tuple[int, int], ...] = tuple((i, j) for i in range(len(WHEELS)) for j in range(i + 1, len(WHEELS)))


class Critic(nn.Module):
    """Q values of all 256 joint actions ``(B, 256)`` from unary and pairwise wheel terms."""

    def __init__(self, n_in: int, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        self.n_unary = len(WHEELS) * N_VALVE_CODES
        self.net = mlp(n_in, hidden, self.n_unary + len(PAIRS) * N_VALVE_CODES ** 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.net(x)
        b, n, k = x.shape[0], len(WHEELS), N_VALVE_CODES
        unary = out[:, :self.n_unary].view(b, n, k)
        pair = out[:, self.n_unary:].view(b, len(PAIRS), k, k)
        # a (B, 4, 4, 4, 4) table over (u_rr, u_rl, u_fr, u_fl): wheel i's code runs along axis 4 - i
        q = sum(unary[:, i].reshape(b, *[k if ax == 4 - i else 1 for ax in range(1, 5)]) for i in range(n))
        for p, (i, j) in enumerate(PAIRS):  # i < j: wheel j's axis comes first
            shape = [k if ax in (4 - i, 4 - j) else 1 for ax in range(1, 5)]
            q = q + pair[:, p].transpose(1, 2).reshape(b, *shape)
        return q.reshape(b, N_JOINT_ACTIONS)


def joint_log_probs(logits: torch.Tensor) -> torch.Tensor:
    """Log-probabilities of all 256 joint actions ``(B, 256)`` from per-wheel logits ``(B, 4, 4)``.

    Joint index ``a0 + 4 a1 + 16 a2 + 64 a3``: wheel 0 varies fastest.
    """
    lp = torch.log_softmax(logits, dim=-1)
    joint = (lp[:, 3, :, None, None, None] + lp[:, 2, None, :, None, None] + lp[:, 1, None, None, :, None]
             + lp[:, 0, None, None, None, :])
    return joint.reshape(lp.shape[0], N_JOINT_ACTIONS)
