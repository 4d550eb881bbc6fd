"""Run a batch of braking episodes with a controller in the loop; collect what a test-track logger records."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.contract import OBS_CHANNELS
from pipeline.metrics import BrakingMetrics, braking_metrics
from pipeline.sim.controllers import Controller
from pipeline.sim.scenarios import EpisodeSpec
from pipeline.sim.simulator import TRUTH_CHANNELS, BrakingSim, SimConfig

T_MAX_S = 20.0
POST_ROLL_S = 0.5
V_EPS_KMH = 1.0


@dataclass
class Trace:
    """Recorded batch: measured frames and truth at 100 Hz, commands at 50 Hz, per-episode valid lengths."""

    specs: list[EpisodeSpec]
    controller: str
    frames: np.ndarray  #: (B, T100, 18) measured, contract order
    truth: np.ndarray  #: (B, T100, len(TRUTH_CHANNELS))
    commands: np.ndarray  #: (B, T50, 4) valve codes; command k applies from t = 0.02 k s
    n_frames: np.ndarray  #: (B,) valid 100 Hz samples per episode (until stop + post-roll)
    sim_config: SimConfig

    dt_frame = 0.01

    def channel(self, name: str, truth: bool = True) -> np.ndarray:
        """One channel ``(B, T100)`` from the truth (default) or the measured frames."""
        if truth:
            return self.truth[:, :, TRUTH_CHANNELS.index(name)]
        return self.frames[:, :, OBS_CHANNELS.index(name)]

    def metrics(self, i: int, measured: bool = False) -> BrakingMetrics:
        """Contract metrics of episode ``i`` from ground truth (or from the measured channels)."""
        n = int(self.n_frames[i])
        src = self.frames[i, :n] if measured else self.truth[i, :n]
        names = OBS_CHANNELS if measured else TRUTH_CHANNELS
        col = lambda c: src[:, names.index(c)]  # noqa: E731
        car = self.sim_config.car
        return braking_metrics(
            np.arange(n) * self.dt_frame, col("v"), col("yaw_rate"), col("steer"), col("f_brake"),
            np.stack([col(f"w_{w}") for w in ("fl", "fr", "rl", "rr")], axis=1),
            steering_ratio=car.steering_ratio, wheelbase_m=car.wheelbase_m,
            ideal_distance_m=self.specs[i].ideal_distance_m(), v_eps_kmh=V_EPS_KMH)

    def all_metrics(self) -> list[BrakingMetrics]:
        return [self.metrics(i) for i in range(len(self.specs))]


def run_episodes(specs: list[EpisodeSpec], controller: Controller, config: SimConfig | None = None,
                 t_max: float = T_MAX_S, post_roll: float = POST_ROLL_S, record: bool = True,
                 sim: BrakingSim | None = None) -> Trace:
    """Simulate ``specs`` in one batch with ``controller`` in the loop until every car stopped (+ post-roll).
    ``sim``: an existing simulator to run (a controller that must see it, e.g. the SIL rig; ``config`` unused)."""
    sim = sim or BrakingSim(config)
    obs = sim.reset(specs, record=record)
    controller.reset(sim.seeds)
    stop_t = np.full(len(specs), np.inf)
    onset = np.array([s.t_brake_s for s in specs])
    n_steps = int(round(t_max / 0.02))
    for _ in range(n_steps):
        obs = sim.step(controller.act(obs))
        now = sim.t
        newly = (sim.v_kmh < V_EPS_KMH) & (now > onset) & np.isinf(stop_t)
        stop_t[newly] = now
        if np.all(stop_t + post_roll <= now + 1e-9):
            break
    n_total = len(sim.frames)
    end = np.where(np.isfinite(stop_t), stop_t + post_roll, n_total * Trace.dt_frame)  # never stopped: all of it
    n_frames = np.minimum(np.round(end / Trace.dt_frame).astype(np.int64) + 1, n_total) \
        if record else np.zeros(len(specs), dtype=np.int64)
    return Trace(
        specs=list(specs), controller=controller.name,
        frames=np.stack(sim.frames, axis=1) if record else np.empty((len(specs), 0, 18)),
        truth=np.stack(sim.truth, axis=1) if record else np.empty((len(specs), 0, len(TRUTH_CHANNELS))),
        commands=np.stack(sim.commands, axis=1) if record else np.empty((len(specs), 0, 4), dtype=np.int64),
        n_frames=n_frames, sim_config=sim.cfg)
