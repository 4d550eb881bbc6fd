"""The decoded dataset as tensors for the dynamics model: padded episodes, normalisation, window sampling."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.contract import ACTION_CHANNELS, DT_CONTROL, DYNAMIC_CHANNELS, KMH_PER_MS, OBS_CHANNELS
from pipeline.dataset import read_episode, read_manifest

V_STAND_KMH = 1.0  #: km/h: a speed reading under this is a standing car (the contract's stop)


@dataclass
class EpisodeSet:
    """Episodes of one split, padded to the longest: ``obs (E, T, 18)``, ``u (E, T, 4)``, ``length (E,)``."""

    ids: list[str]
    obs: torch.Tensor
    u: torch.Tensor
    length: torch.Tensor

    def __len__(self) -> int:
        return len(self.ids)


def load_split(root: str | Path, split: str) -> EpisodeSet:
    """All episodes of ``split`` in the decoded dataset at ``root``; clear errors when channels are missing."""
    man = read_manifest(root)
    if "kind" in man and (man["kind"] == "segment").any():
        raise ValueError(f"the dataset at {root} holds whole-log segments (decode.segment: whole, for checking "
                         "logs): the dynamics model learns from brake applications; decode without --whole-log")
    man = man[man["split"] == split]
    if not len(man):
        raise ValueError(f"the dataset at {root} has no {split!r} episodes")
    frames = []
    for path in man["path"]:
        df, _ = read_episode(Path(root) / path)
        missing = [c for c in (*OBS_CHANNELS, *ACTION_CHANNELS) if c not in df]
        if missing:
            raise ValueError(f"{path}: the dynamics model needs every canonical channel; missing {missing}")
        frames.append((df[list(OBS_CHANNELS)].to_numpy(np.float32), df[list(ACTION_CHANNELS)].to_numpy(np.int64)))
    t_max = max(len(o) for o, _ in frames)
    obs = np.zeros((len(frames), t_max, len(OBS_CHANNELS)), dtype=np.float32)
    u = np.full((len(frames), t_max, len(ACTION_CHANNELS)), 3, dtype=np.int64)
    for i, (o, a) in enumerate(frames):
        obs[i, : len(o)], u[i, : len(a)] = o, a
        obs[i, len(o):] = o[-1]  # padding repeats the last sample (masked out of every loss)
    return EpisodeSet(list(man["episode_id"]), torch.from_numpy(obs), torch.from_numpy(u),
                      torch.tensor([len(o) for o, _ in frames]))


@dataclass
class Normaliser:
    """Per-channel mean/std of the observations and of the one-step deltas of the dynamic variables."""

    obs_mean: torch.Tensor
    obs_std: torch.Tensor
    delta_mean: torch.Tensor
    delta_std: torch.Tensor

    @classmethod
    def fit(cls, eps: EpisodeSet) -> Normaliser:
        """Statistics over the valid samples of the (training) episodes."""
        mask = torch.arange(eps.obs.shape[1])[None] < eps.length[:, None]
        x = eps.obs[mask]
        idx = [OBS_CHANNELS.index(c) for c in DYNAMIC_CHANNELS]
        d = (eps.obs[:, 1:, idx] - eps.obs[:, :-1, idx])[mask[:, 1:]]
        return cls(x.mean(0), x.std(0).clamp_min(1e-3), d.mean(0), d.std(0).clamp_min(1e-4))

    def state(self) -> dict[str, torch.Tensor]:
        return {"obs_mean": self.obs_mean, "obs_std": self.obs_std, "delta_mean": self.delta_mean,
                "delta_std": self.delta_std}


def lateral_speed(obs: torch.Tensor) -> torch.Tensor:
    """The car's lateral speed ``(E, T)`` (m/s, positive left) from the episodes' start, where it drives straight
    (0): ``v_y(t) = sum_{k < t} dt (a_y - v r)`` over the accelerometer and yaw-rate readings of ``obs (E, T, 18)``
    (contract units), and 0 from when the car stands (speed under ``V_STAND_KMH``). On a straight the drift is the
    readings' noise: 0.05 m/s² white gives ~0.01 m/s in 3 s (against the simulated car on split friction: within
    0.15 m/s of its 1.4 m/s slide, ``tests/dynamics/test_planar.py``)."""
    iv, iay, ir = (OBS_CHANNELS.index(c) for c in ("v", "ay", "yaw_rate"))
    side = obs[..., iay] - obs[..., iv] / KMH_PER_MS * obs[..., ir]
    vy = torch.nn.functional.pad(DT_CONTROL * side[:, :-1].cumsum(1), (1, 0))
    stood = (obs[..., iv] < V_STAND_KMH).cummax(1).values  # a standing car does not slide (nor does the simulator's)
    return torch.where(stood, torch.zeros_like(vy), vy)


def sample_windows(eps: EpisodeSet, n: int, h: int, m: int, gen: torch.Generator, with_episode: bool = False
                   ) -> tuple[torch.Tensor, ...]:
    """``n`` training windows: ``h`` real observations up to t0, then ``m`` steps to predict.

    Returns ``obs (n, h + m, 18)``, ``u (n, h + m, 4)`` and ``valid (n, m)`` (False past the episode's end), and
    with ``with_episode`` each window's episode index ``(n,)`` and the car's lateral speed at the window's first
    sample ``(n,)`` (m/s, :func:`lateral_speed`) too: a physics model's world and the state a window cannot show.
    """
    e = torch.randint(len(eps), (n,), generator=gen)
    last_start = (eps.length[e] - 2 - (h - 1)).clamp_min(0)
    t0 = (h - 1) + (torch.rand(n, generator=gen) * (last_start + 1).float()).long()
    steps = torch.arange(-(h - 1), m + 1)
    t = (t0[:, None] + steps[None]).clamp(0, eps.obs.shape[1] - 1)
    obs = eps.obs[e[:, None], t]
    u = eps.u[e[:, None], t]
    valid = (t0[:, None] + torch.arange(1, m + 1)[None]) < eps.length[e][:, None]
    if not with_episode:
        return obs, u, valid
    return obs, u, valid, e, lateral_speed(eps.obs)[e, t[:, 0]]
