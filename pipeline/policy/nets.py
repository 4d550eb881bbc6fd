"""Actor and critics of discrete SAC over the 4 x 4 valve actions.

Choice: the actor is four per-wheel categoricals, so ``pi(a|s) = prod_i pi_i(a_i|s)`` and the joint entropy is
the sum of the four; each critic gives Q for all 256 joint actions (index ``u_fl + 4 u_fr + 16 u_rl + 64 u_rr``),
so expectations over the policy are exact sums over the joint distribution (the outer product of the four).
Per-wheel factors keep the policy small and readable.

The joint Q is parameterised to second order: ``Q(s, a) = sum_i q_i(s, a_i) + sum_{i<j} q_ij(s, a_i, a_j)``
(4 x 4 unary + 6 x 16 pairwise terms). Every pair of wheels interacts — left vs right pressure decides yaw,
front vs rear the load transfer — but one stored transition now trains the ten terms its joint action is made
of, which every other joint action shares, instead of one of 256 unrelated outputs (with 256 free outputs the
critic had learned next to nothing after the ~10^4 updates a CPU budget allows).

Two kinds of network (``NETS``, ``policy.net``): ``joint`` (the paper's) computes the actor's 16 logits and the
critic's terms with one MLP over the whole state; ``wheel`` computes the actor's logits and the critic's unary
terms with one network shared by the four wheels (``WheelNet``): it sees one wheel's view of the window — the
car's channels plus that wheel's own speed, pressure and slip (``features.wheel_views``) — plus a learned offset
per wheel, so what one wheel learns about freeing a locked wheel holds for all four, from four times the
samples (the critic's pairwise terms still see the whole state). Measured in bench/RESULTS.md.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from pipeline.contract import N_JOINT_ACTIONS, N_VALVE_CODES, WHEELS
from pipeline.policy.features import PER_STEP, wheel_index, wheel_views


def mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for w in hidden:
        layers += [nn.Linear(n_in, w), nn.ReLU()]
        n_in = w
    return nn.Sequential(*layers, nn.Linear(n_in, n_out))


class WheelNet(nn.Module):
    """``(B, 4, n_out)``: the same MLP on each wheel's view of the input ``(B, h * 22)``, plus a learned offset per
    wheel in its first layer (the same as a one-hot wheel index in the input)."""

    def __init__(self, n_in: int, hidden: tuple[int, ...], n_out: int) -> None:
        super().__init__()
        if not hidden:
            raise ValueError("the wheel network needs at least one hidden layer")
        index = wheel_index()
        self.register_buffer("index", index, persistent=False)
        n_view = n_in // PER_STEP * index.shape[1]
        self.first = nn.Linear(n_view, hidden[0])
        bound = 1.0 / math.sqrt(n_view)
        self.wheel = nn.Parameter(torch.empty(len(WHEELS), hidden[0]).uniform_(-bound, bound))
        self.rest = mlp(hidden[0], hidden[1:], n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.rest(torch.relu(self.first(wheel_views(x, self.index)) + self.wheel))


NETS = ("joint", "wheel")


def _check(net: str) -> None:
    if net not in NETS:
        raise ValueError(f"unknown network kind {net!r}; one of {NETS}")


class Actor(nn.Module):
    """Logits ``(B, 4 wheels, 4 codes)`` from a flattened normalised state (``net``: one of ``NETS``).

    The output layer starts at zero: the untrained actor is the uniform policy (maximum entropy) for every state,
    and its deterministic choice is choice 0 on every wheel (argmax takes the first of equal logits) — a known
    controller, not an arbitrary function of the random weights, so "better than untrained" means one thing
    (``tests/policy/test_learning.py``).
    """

    def __init__(self, n_in: int, hidden: tuple[int, ...] = (256, 256), net: str = "joint") -> None:
        super().__init__()
        _check(net)
        self.kind = net
        self.net = (WheelNet(n_in, hidden, N_VALVE_CODES) if net == "wheel"
                    else mlp(n_in, hidden, len(WHEELS) * N_VALVE_CODES))
        nn.init.zeros_(self.output_layer.weight)
        nn.init.zeros_(self.output_layer.bias)

    @property
    def output_layer(self) -> nn.Linear:
        """The last layer, the one the logits come out of."""
        return self.net.rest[-1] if self.kind == "wheel" else self.net[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).view(-1, len(WHEELS), N_VALVE_CODES)


PAIRS: tuple[tuple[int, int], ...] = tuple((i, j) for i in range(len(WHEELS)) for j in range(i + 1, len(WHEELS)))


class Critic(nn.Module):
    """Q values of all 256 joint actions ``(B, 256)`` from unary (per wheel) and pairwise wheel terms."""

    def __init__(self, n_in: int, hidden: tuple[int, ...] = (256, 256), net: str = "joint") -> None:
        super().__init__()
        _check(net)
        self.n_unary = len(WHEELS) * N_VALVE_CODES
        self.unary = WheelNet(n_in, hidden, N_VALVE_CODES) if net == "wheel" else None
        n_pair = len(PAIRS) * N_VALVE_CODES ** 2
        self.net = mlp(n_in, hidden, n_pair + (self.n_unary if self.unary is None else 0))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.net(x)
        b, n, k = x.shape[0], len(WHEELS), N_VALVE_CODES
        if self.unary is None:
            unary, out = out[:, :self.n_unary].view(b, n, k), out[:, self.n_unary:]
        else:
            unary = self.unary(x)
        pair = out.view(b, len(PAIRS), k, k)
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
