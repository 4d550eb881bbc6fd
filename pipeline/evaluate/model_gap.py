"""The model-vs-simulator gap: the same policy's episode in the learned dynamics model and on the simulated car,
from the same start.

For every episode of a recorded simulator batch of the policy, the model starts from the car's own h-step window
of measured observations at brake onset (the first 50 Hz sample with the pedal force above 30 N) or
``after_onset_steps`` later, with the same driver inputs, and the policy drives it in closed loop until standstill.
At onset the window holds no braking yet, so nothing in it tells the surface; a later start shows the model how
the wheels first responded — the two starts separate what the model cannot know from what it gets wrong. Both
episodes are then compared from
that start: distance to standstill (m), stopping time (s), and the RMSE of the vehicle and wheel speeds (km/h)
over their common length. Where the model's stop is shorter than the car's, a policy trained in it learns an
optimistic picture of its own braking.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from pipeline.contract import DT_CONTROL, KMH_PER_MS, OBS_CHANNELS, WHEELS
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import I_V, ModelEnv, onset_index
from pipeline.dynamics.validate import Rollable
from pipeline.sim.runner import Trace

I_W = [OBS_CHANNELS.index(f"w_{w}") for w in WHEELS]
V_EPS_KMH = 1.0


def grid_episodes(trace: Trace) -> EpisodeSet:
    """The batch on the 50 Hz control grid (measured frames at the control instants and the commands)."""
    obs = trace.frames[:, ::2].astype(np.float32)
    t = min(obs.shape[1], trace.commands.shape[1])
    length = np.minimum((trace.n_frames + 1) // 2, t)
    return EpisodeSet([f"{s.scenario}/{s.seed}" for s in trace.specs], torch.as_tensor(obs[:, :t]),
                      torch.as_tensor(trace.commands[:, :t]), torch.as_tensor(length))


def distance_to_stop(v_kmh: np.ndarray, dt: float = DT_CONTROL, v_eps: float = V_EPS_KMH) -> tuple[float, float]:
    """Distance (m, trapezoid over the speed samples) and time (s) until the speed first falls below ``v_eps``."""
    below = np.flatnonzero(v_kmh < v_eps)
    n = int(below[0]) + 1 if len(below) else len(v_kmh)
    v = v_kmh[:n] / KMH_PER_MS
    return float(np.sum((v[1:] + v[:-1]) / 2) * dt) if n > 1 else 0.0, (n - 1) * dt


def model_vs_sim(model: Rollable, trace: Trace, act: Callable[[torch.Tensor], torch.Tensor], h: int,
                 h_max: int = 1000, after_onset_steps: int = 0) -> list[dict[str, float]]:
    """Per episode of ``trace`` (the policy on the car): its closed-loop episode in ``model`` from the same start,
    and the comparison (see the module docstring)."""
    data = grid_episodes(trace)
    t0 = torch.minimum(onset_index(data.obs, h) + after_onset_steps, data.length - 2).clamp(min=h - 1)
    env = ModelEnv(model, data, h, len(data), h_max=h_max, v_eps=V_EPS_KMH)
    window = env.reset_at(torch.arange(len(data)), t0)
    obs, _ = env.run(window, act, h_max)
    model_sp = torch.cat([window[:, -1:], obs], 1)[..., [I_V, *I_W]].numpy()  # (B, T, 5): v then the wheel speeds
    out = []
    for i in range(len(data)):
        start, end = int(t0[i]), int(data.length[i])
        sim_sp = data.obs[i, start:end][:, [I_V, *I_W]].numpy()
        d_sim, t_sim = distance_to_stop(sim_sp[:, 0])
        d_model, t_model = distance_to_stop(model_sp[i, :, 0])
        n = min(len(sim_sp), int(round(t_model / DT_CONTROL)) + 1, int(round(t_sim / DT_CONTROL)) + 1)
        err = model_sp[i, :n] - sim_sp[:n]
        out.append({"distance_sim_m": d_sim, "distance_model_m": d_model, "distance_gap_m": d_model - d_sim,
                    "stop_time_sim_s": t_sim, "stop_time_model_s": t_model,
                    "v_rmse_kmh": float(np.sqrt(np.mean(err[:, 0] ** 2))),
                    "w_rmse_kmh": float(np.sqrt(np.mean(err[:, 1:] ** 2))),
                    "onset_step": start})
    return out


def model_gap_markdown(rows: dict[str, dict[str, float]]) -> str:
    """Per scenario and start (means over repetitions): distance and stop time from the start on the car and in
    the model, speed RMSEs."""
    head = ["scenario / start", "distance car (m)", "distance model (m)", "gap (m)", "stop car (s)", "stop model (s)",
            "v RMSE (km/h)", "wheel-speed RMSE (km/h)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for sc, r in rows.items():
        out.append("| " + " | ".join([sc, *(f"{r[k]:.2f}" for k in (
            "distance_sim_m", "distance_model_m", "distance_gap_m", "stop_time_sim_s", "stop_time_model_s",
            "v_rmse_kmh", "w_rmse_kmh"))]) + " |")
    return "\n".join(out) + "\n"
