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

from pipeline.dynamics.closed_loop import Act, distance_to_stop, model_vs_recorded
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.validate import Rollable
from pipeline.sim.runner import Trace

__all__ = ["Act", "distance_to_stop", "grid_episodes", "model_gap_markdown", "model_vs_sim"]


def grid_episodes(trace: Trace) -> EpisodeSet:
    """The batch on the 50 Hz control grid (measured frames at the control instants and the commands)."""
    obs = trace.frames[:, ::2].astype(np.float32)
    t = min(obs.shape[1], trace.commands.shape[1])
    length = np.minimum((trace.n_frames + 1) // 2, t)
    return EpisodeSet([f"{s.scenario}/{s.seed}" for s in trace.specs], torch.as_tensor(obs[:, :t]),
                      torch.as_tensor(trace.commands[:, :t]), torch.as_tensor(length))


def model_vs_sim(model: Rollable, trace: Trace, make_act: Callable[[int], Act], h: int, h_max: int = 1000,
                 after_onset_steps: int = 0, draws: int = 1, seed: int = 0) -> list[dict[str, float]]:
    """Per episode of ``trace`` (a controller on the car): its closed-loop episode in ``model`` from the same start,
    the controller acting through ``make_act(n)`` (the act function for ``n`` model episodes), compared
    (:func:`pipeline.dynamics.closed_loop.model_vs_recorded`: distances, stop times, speed RMSEs, decelerations and
    both lock-up verdicts on the measured 50 Hz channels). A physics graph draws, per surface of the trace, only the
    worlds fitted on that surface's recorded runs; with ``draws`` > 1 the model's figures are the means over its
    draws (the lock-up verdict: the share of draws with a lock-up), surface group ``g`` from seed ``seed + g``."""
    return model_vs_recorded(model, grid_episodes(trace), [s.surface for s in trace.specs], make_act, h, h_max,
                             after_onset_steps, draws, seed)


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
