"""The recorded braking steps of the training data as critic transitions, mixed into every SAC batch.

Model roll-outs explore from scratch: a locked wheel is only freed by several `decrease` commands in a row,
which uniform or high-entropy exploration rarely strings together, so the critic never learns what freeing a
wheel is worth (measured: a policy trained on the simulator itself holds locked wheels at full pressure). The
dataset already holds such sequences — the rule controller's runs release locked wheels over and over — with
their true outcomes. As in the offline model-based methods that mix real and model transitions (MBPO, MOPO,
COMBO: a "real ratio" of each batch), a share of every batch comes from here: ``(s, a, r, s', terminal,
discount)`` with the contract's reward on the recorded next observation, ``n``-step sums like ``nstep.py``, and
each sample's own speed augmentation (the same shift on s and s'). Only steps while the driver brakes and the
car moves are used (the part the policy controls).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import BRAKING_N
from pipeline.policy.augment import augment
from pipeline.policy.reward import reward_terms

I_V, I_FB = OBS_CHANNELS.index("v"), OBS_CHANNELS.index("f_brake")


class RecordedTransitions:
    """Every braking step ``t -> t + k`` (``k <= n_step``) of ``data`` with an h-step window behind it."""

    def __init__(self, data: EpisodeSet, h: int, steering_ratio: float, wheelbase_m: float, n_step: int = 1,
                 gamma: float = 0.99, v_eps_kmh: float = 1.0, device: str = "cpu") -> None:
        obs, length = data.obs.to(device), data.length.to(device)
        n_ep, n_t = obs.shape[:2]
        t = torch.arange(n_t, device=device)
        ok = ((t[None] >= h - 1) & (t[None] < length[:, None] - 1) & (obs[..., I_V] > v_eps_kmh)
              & (obs[..., I_FB] > BRAKING_N))
        if not ok.any():
            raise ValueError("the dataset has no braking step with an h-step window behind it")
        e, t0 = ok.nonzero().unbind(1)
        r_step = reward_terms(obs[:, 1:].reshape(-1, len(OBS_CHANNELS)), steering_ratio, wheelbase_m,
                              v_eps_kmh=v_eps_kmh)["total"].view(n_ep, n_t - 1)  # step t -> t + 1
        stop_step = obs[:, 1:, I_V] < v_eps_kmh
        ret = torch.zeros(len(e), device=device)
        disc = torch.ones(len(e), device=device)
        k = torch.zeros(len(e), dtype=torch.long, device=device)
        terminal = torch.zeros(len(e), dtype=torch.bool, device=device)
        alive = torch.ones(len(e), dtype=torch.bool, device=device)
        for j in range(n_step):  # a standstill ends the sum; the recording's end truncates it (bootstrapped)
            tj = (t0 + j).clamp(max=n_t - 2)
            step = alive & (t0 + j < length[e] - 1)
            ret = ret + torch.where(step, disc * r_step[e, tj], 0.0)
            disc = torch.where(step, disc * gamma, disc)
            k = k + step.long()
            terminal = terminal | (step & stop_step[e, tj])
            alive = step & ~stop_step[e, tj]
        u = data.u.to(device)[e, t0]
        self.obs, self.h, self.device = obs, h, device
        self.e, self.t0, self.k = e, t0, k
        self.a = u[:, 0] + 4 * u[:, 1] + 16 * u[:, 2] + 64 * u[:, 3]
        self.r, self.terminal, self.discount = ret, terminal.float(), disc

    def __len__(self) -> int:
        return len(self.e)

    def windows(self, idx: torch.Tensor, end_offset: torch.Tensor | None = None) -> torch.Tensor:
        """The h-step windows ``(n, h, 18)`` ending at step ``t0 (+ end_offset)`` of transitions ``idx``."""
        end = self.t0[idx] + (0 if end_offset is None else end_offset)
        steps = torch.arange(-(self.h - 1), 1, device=self.device)
        return self.obs[self.e[idx, None], end[:, None] + steps[None]]

    def sample(self, n: int, v_aug: torch.Tensor, state: Callable[[torch.Tensor], torch.Tensor],
               gen: torch.Generator | None = None, aug_mode: str = "shift") -> tuple[torch.Tensor, ...]:
        """``n`` uniform transitions as ``(s, a, r, s', terminal, discount)``; ``v_aug (n,)`` km/h moves each
        one's speeds (``augment.py``, ``aug_mode``), ``state(window)`` makes the network input (``Policy.state``)."""
        idx = torch.randint(len(self), (n,), generator=gen, device=self.device)
        s = state(augment(self.windows(idx), v_aug, aug_mode))
        s2 = state(augment(self.windows(idx, self.k[idx]), v_aug, aug_mode))
        return s, self.a[idx], self.r[idx], s2, self.terminal[idx], self.discount[idx]
