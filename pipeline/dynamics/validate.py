"""Validation of a dynamics model the way the paper shows it: full-episode roll-outs against the recording.

From the first ``h`` real observations of each validation episode, the model replays the recorded valve codes
and driver inputs to the episode's end, feeding itself its own predictions. Errors per variable group at
horizons 1, 10, 50 and the full length (over the first H predicted steps), final-speed and stop-time errors,
the per-step error curves, and figures like the paper's "model roll-out vs real".
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from pipeline.contract import DT_CONTROL, OBS_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.graph import BODY

GROUPS = {"pressure": PRESSURE_CHANNELS, "wheel": WHEEL_SPEED_CHANNELS, "body": BODY, "speed": ("v",)}
HORIZONS = (1, 10, 50, None)
V_EPS = 1.0


class Rollable(Protocol):
    """What the validation and the model environment need of a dynamics model."""

    def warm_up(self, window: torch.Tensor, generator: torch.Generator | None = None): ...
    def predict(self, state, obs: torch.Tensor, u: torch.Tensor, driver_next: torch.Tensor, sample: bool = False,
                generator: torch.Generator | None = None): ...
    def advance(self, state, obs: torch.Tensor): ...


@torch.no_grad()
def rollout(model: Rollable, eps: EpisodeSet, h: int, device: str = "cpu", worlds: torch.Tensor | None = None
            ) -> torch.Tensor:
    """Predicted observations ``(E, T, 18)``: the first ``h`` are the real ones, the rest the model's; a physics
    graph replays each episode in ``worlds (E, 6)`` (``train.fit_worlds``), else in its worlds' mean."""
    obs, u = eps.obs.to(device), eps.u.to(device)
    pred = obs.clone()
    state = model.warm_up(obs[:, :h])
    if isinstance(state, dict) and "u_prev" in state:  # the recorded code before the first predicted step
        state["u_prev"] = u[:, h - 2]
    if worlds is not None:
        state["world"] = worlds.to(device)
    cur = obs[:, h - 1]
    for t in range(h - 1, obs.shape[1] - 1):
        nxt, _, _ = model.predict(state, cur, u[:, t], obs[:, t + 1])
        pred[:, t + 1] = nxt
        state = model.advance(state, nxt)
        cur = nxt
    return pred.cpu()


def steps_to_stop(v: np.ndarray) -> int:
    """Steps of the speed trace ``v`` (km/h) before it first falls below ``V_EPS``; ``len(v)`` when it never does."""
    below = np.flatnonzero(v < V_EPS)
    return int(below[0]) if below.size else len(v)


def _stop_time(v: np.ndarray, n: int) -> float:
    return steps_to_stop(v[:n]) * DT_CONTROL


def metrics(pred: torch.Tensor, eps: EpisodeSet, h: int, scale: torch.Tensor) -> dict[str, float]:
    """RMSE/MAE per group at each horizon (physical units), normalised overall error, final-speed and
    stop-time errors. ``scale`` (18,) normalises channels for the overall score."""
    out: dict[str, float] = {}
    real, p = eps.obs.numpy(), pred.numpy()
    lengths = eps.length.numpy()
    for hz in HORIZONS:
        tag = "full" if hz is None else str(hz)
        masks = np.zeros(real.shape[:2], dtype=bool)
        for e, n in enumerate(lengths):
            end = n if hz is None else min(n, h + hz)
            masks[e, h:end] = True
        for g, chans in GROUPS.items():
            idx = [OBS_CHANNELS.index(c) for c in chans]
            err = (p[..., idx] - real[..., idx])[masks]
            out[f"{g}.rmse@{tag}"] = float(np.sqrt((err**2).mean()))
            out[f"{g}.mae@{tag}"] = float(np.abs(err).mean())
    full = np.zeros(real.shape[:2], dtype=bool)
    for e, n in enumerate(lengths):
        full[e, h:n] = True
    norm_err = ((p - real) / scale.numpy())[full]
    out["normalised_rmse@full"] = float(np.sqrt((norm_err**2).mean()))
    iv = OBS_CHANNELS.index("v")
    out["final_speed_error_kmh"] = float(np.mean([abs(p[e, n - 1, iv] - real[e, n - 1, iv])
                                                  for e, n in enumerate(lengths)]))
    out["stop_time_error_s"] = float(np.mean([abs(_stop_time(p[e, :, iv], n) - _stop_time(real[e, :, iv], n))
                                              for e, n in enumerate(lengths)]))
    return out


def error_curve(pred: torch.Tensor, eps: EpisodeSet, h: int, scale: torch.Tensor) -> np.ndarray:
    """Normalised RMSE over all dynamic channels at each roll-out step k = 1.. (NaN where no episode is left)."""
    real, p = eps.obs.numpy(), pred.numpy()
    steps = real.shape[1] - h
    curve = np.full(steps, np.nan)
    for k in range(steps):
        alive = eps.length.numpy() > h + k
        if alive.any():
            e = (p[alive, h + k] - real[alive, h + k]) / scale.numpy()
            curve[k] = float(np.sqrt((e**2).mean()))
    return curve


def plot_rollout(pred: torch.Tensor, eps: EpisodeSet, e: int, path: str | Path, title: str) -> Path:
    """The paper's figure: model roll-out (orange) vs recorded (blue) for pressures, wheel speeds, speed,
    acceleration and yaw rate of one episode."""
    from pipeline.plots import plt, save_figure

    n = int(eps.length[e])
    t = np.arange(n) * 0.02
    panels = [*[(c, "MPa") for c in PRESSURE_CHANNELS], *[(c, "km/h") for c in WHEEL_SPEED_CHANNELS],
              ("v", "km/h"), ("ax", "m/s²"), ("yaw_rate", "rad/s")]
    fig, axes = plt.subplots(4, 3, figsize=(12, 9), sharex=True)
    for ax, (c, unit) in zip(axes.flat, panels, strict=False):
        i = OBS_CHANNELS.index(c)
        ax.plot(t, eps.obs[e, :n, i], color="tab:blue", lw=1.2, label="recorded")
        ax.plot(t, pred[e, :n, i], color="tab:orange", lw=1.2, label="model")
        ax.set_title(f"{c} ({unit})", fontsize=9)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path, dpi=90)
