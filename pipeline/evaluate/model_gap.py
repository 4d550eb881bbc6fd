"""The model-vs-simulator gap: the same controller's episode (the policy, ``abs``, ``rule``) in the learned dynamics
model and on the simulated car, from the same start.

For every episode of a recorded simulator batch of the controller, the model starts from the car's own h-step
window of measured observations at brake onset (the first 50 Hz sample with the pedal force above 30 N) or
``after_onset_steps`` later, with the same driver inputs, and the controller drives it in closed loop until
standstill; a physics graph draws the friction worlds of the surface the car is on. At onset the window holds no
braking yet, so nothing in it tells the surface; a later start shows the model how the wheels first responded —
the two starts separate what the model cannot know from what it gets wrong. Both episodes are then compared from
that start: distance to standstill (m), stopping time (s), the RMSE of the vehicle and wheel speeds (km/h) and
the mean deceleration (m/s²) over their common length, and the lock-up verdicts. Where the model's stop is
shorter than the car's, a policy trained in it learns an optimistic picture of its own braking.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from pipeline.contract import DT_CONTROL, KMH_PER_MS, OBS_CHANNELS, WHEELS
from pipeline.dynamics.closed_loop import surface_worlds
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import I_V, ModelEnv, onset_index
from pipeline.dynamics.validate import Rollable
from pipeline.metrics import lock_times
from pipeline.sim.runner import Trace

Act = Callable[[torch.Tensor], torch.Tensor]  #: valve codes (B, 4) from windows (B, h, 18)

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


def model_vs_sim(model: Rollable, trace: Trace, make_act: Callable[[int], Act], h: int, h_max: int = 1000,
                 after_onset_steps: int = 0, draws: int = 1, seed: int = 0) -> list[dict[str, float]]:
    """Per episode of ``trace`` (a controller on the car): its closed-loop episode in ``model`` from the same start,
    the controller acting through ``make_act(n)`` (the act function for ``n`` model episodes), and the comparison
    (see the module docstring) with both lock-up verdicts (1.0: a wheel locked, the contract's thresholds on the
    measured 50 Hz channels). A
    physics graph draws, per surface of the trace, only the worlds fitted on that surface's recorded runs
    (``closed_loop.surface_worlds``; a surface it has no world of draws from all); with ``draws`` > 1 every start
    is rolled out that many times, and the model's figures are the means over its draws (the lock-up verdict: the
    share of draws with a lock-up). The model's draws of surface group ``g`` (in the order the trace first shows
    the surfaces) come from seed ``seed + g``."""
    data = grid_episodes(trace)
    t0 = torch.minimum(onset_index(data.obs, h) + after_onset_steps, data.length - 2).clamp(min=h - 1)
    surfaces = [s.surface for s in trace.specs]
    model_sp: dict[int, list[np.ndarray]] = {}
    for g, surface in enumerate(dict.fromkeys(surfaces)):
        idx = torch.tensor([i for i, s in enumerate(surfaces) if s == surface]).repeat(draws)
        sub = EpisodeSet([data.ids[i] for i in idx], data.obs[idx], data.u[idx], data.length[idx])
        with surface_worlds(model, surface):
            env = ModelEnv(model, sub, h, len(idx), h_max=h_max, v_eps=V_EPS_KMH, seed=seed + g)
            window = env.reset_at(torch.arange(len(idx)), t0[idx])
            obs, _ = env.run(window, make_act(len(idx)), h_max)
        pred = torch.cat([window[:, -1:], obs], 1)[..., [I_V, *I_W]].numpy()  # (n, T, 5): v, then the wheels
        for j, i in enumerate(idx.tolist()):
            model_sp.setdefault(i, []).append(pred[j])
    out = []
    for i in range(len(data)):
        start, end = int(t0[i]), int(data.length[i])
        sim_sp = data.obs[i, start:end][:, [I_V, *I_W]].numpy()
        rows = [_compare(sim_sp, m) for m in model_sp[i]]
        out.append({k: float(np.mean([r[k] for r in rows])) for k in rows[0]} | {"onset_step": start})
    return out


def _compare(sim_sp: np.ndarray, model_sp: np.ndarray) -> dict[str, float]:
    """One start's comparison: speeds ``(T, 5)`` (km/h; v, then the wheels) on the car and in the model."""
    d_sim, t_sim = distance_to_stop(sim_sp[:, 0])
    d_model, t_model = distance_to_stop(model_sp[:, 0])
    ends = {"sim": int(round(t_sim / DT_CONTROL)) + 1, "model": int(round(t_model / DT_CONTROL)) + 1}
    n = min(len(sim_sp), *ends.values())
    err = model_sp[:n] - sim_sp[:n]
    pair = (("sim", sim_sp), ("model", model_sp))
    locked = {side: float(lock_times(x[:ends[side], 0], x[:ends[side], 1:], DT_CONTROL).sum() > 0)
              for side, x in pair}  # each side until its own standstill, on the measured 50 Hz channels
    decel = {side: float(x[0, 0] - x[n - 1, 0]) / KMH_PER_MS / max((n - 1) * DT_CONTROL, DT_CONTROL)
             for side, x in pair}
    return {"distance_sim_m": d_sim, "distance_model_m": d_model, "distance_gap_m": d_model - d_sim,
            "stop_time_sim_s": t_sim, "stop_time_model_s": t_model,
            "v_rmse_kmh": float(np.sqrt(np.mean(err[:, 0] ** 2))),
            "w_rmse_kmh": float(np.sqrt(np.mean(err[:, 1:] ** 2))),
            "decel_sim_mps2": decel["sim"], "decel_model_mps2": decel["model"],
            "lock_sim": locked["sim"], "lock_model": locked["model"]}


def model_gap_markdown(rows: dict[str, dict[str, float]]) -> str:
    """Per scenario, controller and start (means over repetitions): distance and stop time from the start on the car
    and in the model, the model's distance over the car's, the share of runs with a lock-up on each, speed RMSEs."""
    head = ["scenario / controller / start", "distance car (m)", "distance model (m)", "model / car",
            "lock-up car", "lock-up model", "stop car (s)", "stop model (s)", "v RMSE (km/h)",
            "wheel-speed RMSE (km/h)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for sc, r in rows.items():
        ratio = r["distance_model_m"] / r["distance_sim_m"] if r["distance_sim_m"] > 0 else float("nan")
        out.append("| " + " | ".join([sc, f"{r['distance_sim_m']:.2f}", f"{r['distance_model_m']:.2f}",
                                      f"{ratio:.3f}", f"{r['lock_sim']:.1f}", f"{r['lock_model']:.1f}",
                                      *(f"{r[k]:.2f}" for k in ("stop_time_sim_s", "stop_time_model_s",
                                                                "v_rmse_kmh", "w_rmse_kmh"))]) + " |")
    return "\n".join(out) + "\n"
