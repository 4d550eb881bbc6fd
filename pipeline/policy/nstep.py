"""n-step transitions from batched one-step roll-outs.

A valve command shows in the wheel speeds a few 20 ms steps later (valve delay, pressure build, wheel inertia);
with one-step targets a critic needs many updates to carry that back to the action that caused it. With n-step
targets ``y = r_t + gamma r_{t+1} + ... + gamma^(k-1) r_{t+k-1} + gamma^k (1 - terminal) V(s_{t+k})`` (``k = n``, or
fewer steps when the episode ended first: a terminal ends the sum without a bootstrap, a time-limit truncation
bootstraps from the state it stopped in) the reward of the next n steps reaches the action in one update.
``n = 1`` gives the one-step transitions unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class _Pending:
    s: torch.Tensor  #: (B, D) state the action was taken in
    a: torch.Tensor  #: (B,) joint action
    ret: torch.Tensor  #: (B,) discounted reward sum so far
    discount: torch.Tensor  #: (B,) gamma^k for the k rewards summed
    alive: torch.Tensor  #: (B,) bool: not emitted yet


class NStep:
    """Accumulates ``B`` parallel episodes' steps; ``push`` returns the transitions that are complete."""

    def __init__(self, n: int, gamma: float) -> None:
        if n < 1:
            raise ValueError(f"n-step returns need n >= 1, got {n}")
        self.n, self.gamma = n, gamma
        self.pending: list[_Pending] = []

    def push(self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor, s2: torch.Tensor, terminal: torch.Tensor,
             truncated: torch.Tensor) -> tuple[torch.Tensor, ...] | None:
        """One step of all episodes; returns ``(s, a, return, s_next, terminal, discount)`` of the transitions
        completed by it (n steps summed, or the episode ended), or None."""
        for p in self.pending:
            p.ret = p.ret + p.discount * r * p.alive
            p.discount = torch.where(p.alive, p.discount * self.gamma, p.discount)
        ones = torch.ones_like(r, dtype=torch.bool)
        self.pending.append(_Pending(s, a, r.clone(), torch.full_like(r, self.gamma), ones))
        ended = terminal | truncated
        out = []
        for i, p in enumerate(self.pending):
            full = i == 0 and len(self.pending) == self.n
            rows = p.alive & (ended | full)
            if rows.any():
                out.append((p.s[rows], p.a[rows], p.ret[rows], s2[rows], terminal[rows].float(), p.discount[rows]))
                p.alive = p.alive & ~rows
        if len(self.pending) == self.n:
            self.pending.pop(0)
        if not out:
            return None
        return tuple(torch.cat(parts) for parts in zip(*out, strict=True))
