"""Sensors of the test car: each canonical channel with latency, Gaussian noise and quantisation.

The true signals of every 1 kHz physics step go into a ring buffer (written by the kernel); a sample at time t
reads each channel at ``t - latency``, adds noise (counter-based, so reproducible per episode) and rounds to the
channel's CAN resolution (the DBC's factor: ``data/dbc/reinvbc_testcar.dbc``). ``az`` is gravity-compensated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.contract import OBS_CHANNELS
from pipeline.sim import noise

# channel -> (latency s, noise std in channel units, resolution in channel units, non-negative?)
SENSOR_SPEC: dict[str, tuple[float, float, float, bool]] = {
    "v": (0.020, 0.05, 0.01, True),  # optical ground-speed sensor (Correvit-like), filtered
    **{f"w_{w}": (0.010, 0.05, 0.01, True) for w in ("fl", "fr", "rl", "rr")},  # tooth wheels, ESC filter
    "ax": (0.010, 0.05, 0.001, False),
    "ay": (0.010, 0.05, 0.001, False),
    "az": (0.010, 0.08, 0.001, False),
    "pitch_rate": (0.010, 0.002, 0.0002, False),
    "roll_rate": (0.010, 0.002, 0.0002, False),
    "yaw_rate": (0.010, 0.002, 0.0002, False),
    **{f"p_{w}": (0.004, 0.02, 0.01, True) for w in ("fl", "fr", "rl", "rr")},  # HCU pressure sensors
    "f_brake": (0.010, 1.0, 0.25, True),
    "f_acc": (0.010, 0.5, 0.25, True),
    "steer": (0.010, 0.0005, 0.001, False),
}
assert tuple(SENSOR_SPEC) == OBS_CHANNELS


@dataclass(frozen=True)
class SensorParams:
    """Scaling of the sensor model, for robustness studies (1.0 and 0.0 = the car as built)."""

    noise_scale: float = 1.0  #: multiplies every noise std
    extra_delay: float = 0.0  #: added to every channel's latency (s)
    quantise: bool = True
    spec: dict[str, tuple[float, float, float, bool]] = field(default_factory=lambda: dict(SENSOR_SPEC))


class SensorBank:
    """Latency ring buffer plus noise and quantisation for a batch of episodes."""

    def __init__(self, params: SensorParams, physics_dt: float, seeds: np.ndarray, first: np.ndarray) -> None:
        spec = [params.spec[c] for c in OBS_CHANNELS]
        self.lag = np.array([round((s[0] + params.extra_delay) / physics_dt) for s in spec], dtype=np.int64)
        self.std = np.array([s[1] for s in spec]) * params.noise_scale
        self.res = np.array([s[2] for s in spec])
        self.nonneg = np.array([s[3] for s in spec])
        self.quantise = params.quantise
        self.seeds = seeds
        self.size = int(self.lag.max()) + 1
        self.ring = np.ascontiguousarray(np.repeat(first[None], self.size, axis=0))  # (L, B, C)
        self._cols = np.arange(len(spec))

    def sample(self, k: int, counter: int) -> np.ndarray:
        """Measured channels ``(B, C)`` after physics step ``k`` (the ring holds step ``k`` at ``k % L``);
        ``counter`` indexes the noise draw (one per sample instant)."""
        delayed = self.ring[(k - self.lag) % self.size, :, self._cols].T
        meas = delayed + self.std * noise.normal(self.seeds, counter, len(self.std), stream=1)
        if self.quantise:
            meas = np.round(meas / self.res) * self.res
        return np.where(self.nonneg, np.maximum(meas, 0.0), meas)
