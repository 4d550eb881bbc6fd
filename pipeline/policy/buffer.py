"""A replay buffer on the tensor device (no per-step round trip to numpy)."""

from __future__ import annotations

import torch


class ReplayBuffer:
    """Ring buffer of ``(state, action, reward, next_state, terminal, discount)``; states are flat float tensors,
    ``discount`` is the factor on the next state's value (gamma, or gamma^k for a k-step return)."""

    def __init__(self, capacity: int, state_dim: int, device: str = "cpu") -> None:
        self.capacity, self.device = capacity, device
        self.s = torch.zeros(capacity, state_dim, device=device)
        self.s2 = torch.zeros(capacity, state_dim, device=device)
        self.a = torch.zeros(capacity, dtype=torch.long, device=device)
        self.r = torch.zeros(capacity, device=device)
        self.d = torch.zeros(capacity, device=device)
        self.g = torch.zeros(capacity, device=device)
        self.pos, self.size = 0, 0

    def add(self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor, s2: torch.Tensor, terminal: torch.Tensor,
            discount: torch.Tensor) -> None:
        """Append a batch of transitions (``a`` joint action indices, ``terminal`` 1 only for real ends)."""
        n = s.shape[0]
        idx = (self.pos + torch.arange(n, device=self.device)) % self.capacity
        self.s[idx], self.a[idx], self.r[idx], self.s2[idx], self.d[idx] = s, a, r, s2, terminal.float()
        self.g[idx] = discount
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, n: int, gen: torch.Generator | None = None) -> tuple[torch.Tensor, ...]:
        """A uniform batch of stored transitions."""
        if self.size == 0:
            raise ValueError("the replay buffer is empty")
        idx = torch.randint(self.size, (n,), generator=gen, device=self.device)
        return self.s[idx], self.a[idx], self.r[idx], self.s2[idx], self.d[idx], self.g[idx]
