"""The simplest rung of the physics graph: its equations with the simulated car's own parameters — the data sheet
(``VehicleParams.data_sheet``), the true tyre curve of each side, the body's true pitch and cornering stiffness —
fed the car's true wheel pressures and driver inputs (noise-free, no sensor lag), rolled from the brake onset to the
stop. What is left between its stopping distance and the car's is the equations' own error, before any fit: the
structure and the integration (``bench/graph_rung.py``, issue "A learned model that is right in closed loop from
the brake onset").
"""

from __future__ import annotations

import math

import numpy as np
import torch

from pipeline.contract import KMH_PER_MS, OBS_CHANNELS
from pipeline.dynamics.datasheet import DataSheet
from pipeline.dynamics.physics import CORNER0, PITCH_INIT, PREDICTS, BrakingPhysics
from pipeline.sim.params import VehicleParams
from pipeline.sim.scenarios import TEST_TRACK
from pipeline.sim.tyre import SURFACES

I = {c: OBS_CHANNELS.index(c) for c in OBS_CHANNELS}
V_STOP_KMH = 1.0


def car_sheet() -> DataSheet:
    """The simulated test car's data sheet (what its maker would publish)."""
    return DataSheet.from_mapping(VehicleParams().data_sheet())


def true_graph(substeps: int, pitch: bool, coupled: bool, planar: bool) -> BrakingPhysics:
    """A physics graph with the simulated car's parameters where the graph has them."""
    car = VehicleParams()
    ph = BrakingPhysics(worlds=1, substeps=substeps, pitch=pitch, coupled=coupled, planar=planar,
                        known=car_sheet().gains())
    if planar:
        with torch.no_grad():
            ph.log_corner.fill_(math.log(car.cornering_scale / CORNER0))
    if pitch:  # the car's pitch: 1.5 Hz, damping 0.5, the accelerometer's tilt g * pitch_gain per m/s²
        true = (car.susp_freq_hz, car.susp_damping, 9.81 * car.pitch_gain)
        with torch.no_grad():
            ph.log_pitch.copy_(torch.tensor([math.log(t / s) for t, s in zip(true, PITCH_INIT, strict=True)]))
    return ph


def world_row(surface: str) -> torch.Tensor:
    """The graph's world row ``(1, 6)`` of a catalogue surface role: Burckhardt's ``c1, c2, c3`` as level, ``a``,
    ``b = c3 / c1`` per side (left, right; split: high on the left)."""
    hi, lo = SURFACES[TEST_TRACK.high], SURFACES[TEST_TRACK.low]
    left, right = {"high": (hi, hi), "low": (lo, lo), "split": (hi, lo)}[surface]
    return torch.tensor([[left.c1, right.c1, left.c2, right.c2, left.c3 / left.c1, right.c3 / right.c1]])


def distance_ratio(ph: BrakingPhysics, truth: np.ndarray, world: torch.Tensor) -> float:
    """The graph's stopping distance over the car's from the step before the onset; ``truth (T, 18)`` at 50 Hz."""
    t = int(np.argmax(truth[:, I["f_brake"]] > 0)) - 1
    obs = torch.tensor(truth[t:t + 1], dtype=torch.float32)
    state = [truth[t, 0] / KMH_PER_MS, *(truth[t, 1:5] / KMH_PER_MS)] + [0.0, 0.0] * ph.pitch + [0.0, 0.0] * ph.planar
    st, dist, v0 = torch.tensor([state], dtype=torch.float32), 0.0, truth[t:, 0] / KMH_PER_MS
    with torch.no_grad():
        while t + 1 < len(truth) and float(st[0, 0]) * KMH_PER_MS > V_STOP_KMH:
            nxt = torch.tensor(truth[t + 1:t + 2], dtype=torch.float32)
            out, st = ph(obs, nxt, world, st)
            dist += 0.01 * (float(obs[0, I["v"]]) + float(out[0, PREDICTS.index("v")])) / KMH_PER_MS
            obs = nxt.clone()
            for name in PREDICTS:
                obs[:, I[name]] = out[:, PREDICTS.index(name)]
            t += 1
    stop = int(np.argmax(v0 * KMH_PER_MS < V_STOP_KMH)) or len(v0) - 1
    return dist / float(np.sum(0.01 * (v0[1:stop + 1] + v0[:stop])))
