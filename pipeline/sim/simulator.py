"""The batched braking simulator: B episodes advanced together, 1 kHz physics, 50 Hz control, 100 Hz sensors.

``BrakingSim.reset(specs)`` starts a batch; ``step(u)`` applies valve codes ``u (B, 4)`` for one 20 ms control
period and returns the measured observation (the paper's o_t, contract channel order) at its end. When
recording, the 10 ms sensor frames (for the CAN bus), the ground truth and the commands are kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.contract import DT_CONTROL, KMH_PER_MS, OBS_CHANNELS, Valve
from pipeline.sim import kernel
from pipeline.sim.driver import cruise_pedal, steering_for_curvature
from pipeline.sim.hydraulics import HydraulicsParams
from pipeline.sim.road import RoadBatch
from pipeline.sim.scenarios import EpisodeSpec
from pipeline.sim.sensors import SensorBank, SensorParams
from pipeline.sim.vehicle import VehicleParams

SENSOR_PERIOD = 0.01  #: sensor sampling period (s): the 10 ms CAN messages
TRUTH_EXTRA = ("x", "y", "psi", "vy", "mu_fl", "mu_fr", "mu_rl", "mu_rr", "pm")
TRUTH_CHANNELS = (*OBS_CHANNELS, *TRUTH_EXTRA)
"""Ground truth kept when recording: the 18 observation channels without sensor effects, then position (m),
heading (rad), lateral speed (m/s), used friction per wheel and master pressure (MPa)."""


@dataclass(frozen=True)
class SimConfig:
    """Everything physical about the car and the rig; scenarios vary per episode, this per study."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    hydraulics: HydraulicsParams = field(default_factory=HydraulicsParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    physics_hz: int = 1000
    mass_offset_kg: float = 0.0  #: payload added to the curb weight

    @property
    def car(self) -> VehicleParams:
        """The vehicle with the study's payload."""
        return replace(self.vehicle, mass=self.vehicle.mass + self.mass_offset_kg)


class BrakingSim:
    """A batch of braking episodes in the simulator. One batch at a time; ``reset`` starts the next."""

    def __init__(self, config: SimConfig | None = None, jit: bool = True) -> None:
        self.cfg = config or SimConfig()
        self.car = self.cfg.car
        self.dt = 1.0 / self.cfg.physics_hz
        self.substeps = round(DT_CONTROL * self.cfg.physics_hz)
        self.sensor_every = round(SENSOR_PERIOD * self.cfg.physics_hz)
        if abs(self.substeps * self.dt - DT_CONTROL) > 1e-12 or self.substeps % self.sensor_every:
            raise ValueError(f"physics_hz={self.cfg.physics_hz} must divide the 50 Hz and 100 Hz clocks")
        self.valve_delay_steps = round(self.cfg.hydraulics.valve_delay / self.dt)
        self.prm, self.wheel = kernel.pack(self.car, self.cfg.hydraulics)
        self._advance = kernel.advance if jit else kernel.advance.py_func

    def _rows(self, specs: list[EpisodeSpec]) -> dict[str, np.ndarray]:
        """Initial arrays of a set of episodes (every per-episode array of the batch, by name)."""
        car = self.car
        col = lambda name: np.array([getattr(s, name) for s in specs], dtype=np.float64)  # noqa: E731
        v0 = col("v0_kmh") / KMH_PER_MS
        road = RoadBatch([s.layout for s in specs], col("mu_scale"))
        steer = steering_for_curvature(car, road.curvature)
        episode = np.stack([col("t_brake_s"), col("f_brake_target"), col("pedal_ramp_s"), cruise_pedal(car, v0),
                            steer / car.steering_ratio, steer, road.curvature, np.zeros(len(specs))], axis=1)
        state = np.zeros((len(specs), kernel.NSTATE))
        state[:, kernel.VX] = v0
        state[:, kernel.R] = v0 * road.curvature  # steady cornering on a curved road
        state[:, kernel.F_ACC] = episode[:, kernel.F_CRUISE]
        p, mu = np.zeros((len(specs), 4)), np.zeros((len(specs), 4))
        omega = np.repeat(v0[:, None] / car.rolling_radius, 4, axis=1)
        first = np.zeros((len(specs), len(OBS_CHANNELS)))
        for i in range(len(specs)):
            kernel.truth_row(state[i], p[i], omega[i], car.rolling_radius, steer[i], first[i])
        return {"episode": episode, "state": state, "p": p, "mu": mu, "omega": omega, "first": first,
                "starts": road.starts, "coef": road.coef, "curvature": road.curvature,
                "seeds": np.array([s.seed for s in specs], dtype=np.uint64)}

    def reset(self, specs: list[EpisodeSpec], record: bool = False) -> np.ndarray:
        """Start ``specs`` at their initial speed; returns the first measured observation ``(B, 18)``."""
        if not specs:
            raise ValueError("reset needs at least one EpisodeSpec")
        self.specs = list(specs)
        self.b = len(specs)
        rows = self._rows(self.specs)
        self.episode, self.state, self.p, self.mu, self.omega = (rows[k] for k in ("episode", "state", "p", "mu",
                                                                                   "omega"))
        self.road_starts, self.road_coef, self.curvature = rows["starts"], rows["coef"], rows["curvature"]
        self.seeds = rows["seeds"]
        self.u = np.full((self.b, 4), int(Valve.NO_CONTROL), dtype=np.int64)
        self.k = 0  # physics steps taken by the batch
        self.n_samples = 0  # sensor samples taken by the batch
        self.sample0 = np.zeros(self.b, dtype=np.int64)  # each episode's first sample (noise counter origin)
        self.sensors = SensorBank(self.cfg.sensors, self.dt, self.seeds, rows["first"])
        self.record = record
        self.frames: list[np.ndarray] = []  # measured (B, 18) every 10 ms
        self.truth: list[np.ndarray] = []  # TRUTH_CHANNELS (B, 27) every 10 ms
        self.commands: list[np.ndarray] = []  # (B, 4) at every control instant
        return self._sample()

    def reset_rows(self, idx: np.ndarray, specs: list[EpisodeSpec]) -> np.ndarray:
        """Restart the episodes at rows ``idx`` as ``specs`` (others carry on); returns their observations."""
        idx = np.asarray(idx, dtype=np.int64)
        if len(idx) != len(specs):
            raise ValueError("reset_rows needs one EpisodeSpec per row")
        if self.record:
            raise ValueError("reset_rows is for training loops; recording batches reset as a whole")
        rows = self._rows(specs)
        rows["episode"][:, kernel.K_START] = self.k
        for name, arr in (("episode", self.episode), ("state", self.state), ("p", self.p), ("mu", self.mu),
                          ("omega", self.omega), ("starts", self.road_starts), ("coef", self.road_coef),
                          ("curvature", self.curvature), ("seeds", self.seeds)):
            arr[idx] = rows[name]
        for i, s in zip(idx, specs, strict=True):
            self.specs[i] = s
        self.u[idx] = int(Valve.NO_CONTROL)
        self.sensors.ring[:, idx] = rows["first"][None]
        self.sample0[idx] = self.n_samples
        return self.sensors.sample(self.k, self.n_samples - self.sample0)[idx]

    @property
    def t(self) -> float:
        """Simulated time since reset (s)."""
        return self.k * self.dt

    @property
    def v_kmh(self) -> np.ndarray:
        """True forward speed (km/h)."""
        return self.state[:, kernel.VX] * KMH_PER_MS

    def step(self, u: np.ndarray) -> np.ndarray:
        """Apply valve codes ``u (B, 4)`` for one 20 ms control period; returns the next observation."""
        u_new = np.ascontiguousarray(np.asarray(u, dtype=np.int64).reshape(self.b, 4))
        if u_new.min() < 0 or u_new.max() > 3:
            raise ValueError("valve codes must be in 0..3")
        if self.record:
            self.commands.append(u_new.copy())
        switch = self.k + self.valve_delay_steps
        for _ in range(self.substeps // self.sensor_every):
            self._advance(self.sensor_every, self.k, self.dt, self.prm, self.wheel, self.episode,
                          self.road_starts, self.road_coef, self.state, self.p, self.omega, self.mu, self.u,
                          u_new, switch, self.sensors.ring)
            self.k += self.sensor_every
            obs = self._sample()
        self.u = u_new
        return obs

    def _sample(self) -> np.ndarray:
        obs = self.sensors.sample(self.k, self.n_samples - self.sample0)
        self.n_samples += 1
        if self.record:
            self.frames.append(obs)
            truth = self.sensors.ring[self.k % self.sensors.size]
            st = self.state
            self.truth.append(np.concatenate(
                [truth, st[:, [kernel.X, kernel.Y, kernel.PSI, kernel.VY]], self.mu, st[:, [kernel.PM]]], axis=1))
        return obs
