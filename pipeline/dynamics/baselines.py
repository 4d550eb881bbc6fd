"""Baselines scored side by side with the causal-graph GRU model.

``MLPEnsemble`` is the one-step model of MOPO / OfflineRL-Kit: 7 independently initialised MLPs (trained on
independent batches) over the flattened h-step window and the action, each predicting a Gaussian over the
normalised delta of all dynamic variables, trained by one-step NLL. In a roll-out it predicts the members'
mean (or one random member's sample). The second baseline is our GRU model trained with horizon m = 1
(``TrainParams(m=1)``), which isolates the effect of multi-step training.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from pipeline.contract import DYNAMIC_CHANNELS, N_VALVE_CODES, OBS_CHANNELS, WHEELS
from pipeline.dynamics.data import EpisodeSet, sample_windows
from pipeline.dynamics.model import DYN_IDX, IDX, LOG_STD_MAX, LOG_STD_MIN, gaussian_nll

DRIVER = [IDX[c] for c in ("f_brake", "f_acc", "steer")]


class EnsembleLinear(nn.Module):
    """``members`` independent linear layers applied at once: ``(M, B, in) -> (M, B, out)``."""

    def __init__(self, members: int, n_in: int, n_out: int) -> None:
        super().__init__()
        bound = 1 / math.sqrt(n_in)
        self.w = nn.Parameter(torch.empty(members, n_in, n_out).uniform_(-bound, bound))
        self.b = nn.Parameter(torch.empty(members, 1, n_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.b, x, self.w)


class MLPEnsemble(nn.Module):
    """A probabilistic MLP ensemble dynamics model over the stacked window."""

    def __init__(self, h: int, norm: dict[str, torch.Tensor], members: int = 7, hidden: tuple[int, ...] = (200,) * 3
                 ) -> None:
        super().__init__()
        self.h, self.members = h, members
        for k, v in norm.items():
            self.register_buffer(k, v.clone().float())
        n_in = h * len(OBS_CHANNELS) + N_VALVE_CODES * len(WHEELS) + len(DRIVER)
        layers: list[nn.Module] = []
        for w in hidden:
            layers += [EnsembleLinear(members, n_in, w), nn.SiLU()]
            n_in = w
        self.body = nn.Sequential(*layers)
        self.out = EnsembleLinear(members, n_in, 2 * len(DYNAMIC_CHANNELS))

    def _dist(self, window: torch.Tensor, u: torch.Tensor, driver_next: torch.Tensor, shared: bool = True
              ) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([((window - self.obs_mean) / self.obs_std).flatten(-2),
                       nn.functional.one_hot(u.long(), N_VALVE_CODES).flatten(-2).float(),
                       ((driver_next - self.obs_mean) / self.obs_std)[..., DRIVER]], dim=-1)
        x = x.expand(self.members, *x.shape) if shared else x
        mean, raw = self.out(self.body(x)).chunk(2, dim=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw) + 1)
        return mean, log_std

    def warm_up(self, window: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return window.clone()

    def advance(self, state: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return torch.cat([state[:, 1:], obs[:, None]], dim=1)

    def predict(self, state, obs, u, driver_next, sample: bool = False, generator: torch.Generator | None = None):
        mean, log_std = self._dist(state, u, driver_next)
        if sample:
            pick = torch.randint(self.members, (obs.shape[0],), generator=generator, device=obs.device)
            rows = torch.arange(obs.shape[0], device=obs.device)
            mu, ls = mean[pick, rows], log_std[pick, rows]
            z = mu + torch.randn(mu.shape, generator=generator, device=obs.device) * ls.exp()
        else:
            mu, ls = mean.mean(0), log_std.mean(0)
            z = mu
        nxt = obs.clone()
        for c in DRIVER:
            nxt[:, c] = driver_next[:, c]
        nxt[:, DYN_IDX] = obs[:, DYN_IDX] + z * self.delta_std + self.delta_mean
        return nxt, mu, ls


def train_ensemble(model: MLPEnsemble, eps: EpisodeSet, epochs: int, batch: int, lr: float, seed: int,
                   device: str = "cpu") -> MLPEnsemble:
    """One-step NLL training, each member on its own random batches."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    h = model.h
    per_epoch = max(1, math.ceil(int((eps.length - h).clamp_min(1).sum()) / batch))
    for _ in range(epochs):
        for _ in range(per_epoch):
            obs, u, _ = sample_windows(eps, model.members * batch, h, 1, gen)
            obs = obs.to(device).view(model.members, batch, *obs.shape[1:])
            u = u.to(device).view(model.members, batch, *u.shape[1:])
            mean, log_std = model._dist(obs[:, :, :h], u[:, :, h - 1], obs[:, :, h], shared=False)
            target = ((obs[:, :, h] - obs[:, :, h - 1])[..., DYN_IDX] - model.delta_mean) / model.delta_std
            loss = gaussian_nll(mean, log_std, target).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    model.eval()
    return model
