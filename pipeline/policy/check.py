"""The true-environment check during training: the current policy, deterministic, in the simulator (the test
car) on the three in-distribution scenarios, scored so that the best policy for the car can be kept.

Score (lower is better, dimensionless): ``mean(distance / ideal distance) + lock-up share + max(0, deviation -
1 deg)/deg`` over the checked episodes — the stopping distance relative to the friction limit, with a lock-up
costing as much as doubling the distance and every degree of deviation beyond 1 deg as much again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pipeline.contract import (
    DT_CONTROL,
    OBS_CHANNELS,
    SLIP_BAND,
    WHEEL_SPEED_CHANNELS,
    expected_yaw_rate,
    reward_terms,
)
from pipeline.dynamics.env import BRAKING_N
from pipeline.policy.act import Policy, PolicyController
from pipeline.sim.controllers import Controller, make_controller
from pipeline.sim.runner import Trace, run_episodes
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode

if TYPE_CHECKING:
    from pipeline.config import PolicyConfig

SHORT = {"high_adhesion_straight": "high", "low_adhesion_straight": "low", "split_friction_straight": "split"}


@dataclass(frozen=True)
class SimCheck:
    """In-distribution scenarios at ``speed_kmh``, one episode per noise seed each."""

    speed_kmh: float = 40.0
    seeds: tuple[int, ...] = (1, 2)
    scenarios: tuple[str, ...] = IN_DISTRIBUTION
    heading_weight: float = 0.0  #: the training reward's heading term (``reward.Heading``), for ``sim.objective``
    heading_tolerance_deg: float = 0.0
    slip_band: tuple[float, float] = SLIP_BAND  #: the training reward's slip band, for ``sim.objective``

    def run(self, controller: Controller) -> dict[str, float]:
        """``sim.distance_<surface>`` (m), ``sim.deviation_max`` (deg), ``sim.lockup_share``, ``sim.lock_time``
        (s, mean per episode), ``sim.return`` (the contract's reward summed from brake onset to standstill on the
        measured 50 Hz observations, mean per episode: the number the model return estimates), ``sim.objective``
        (the training reward: the same terms with its slip band, plus its heading term: what SAC maximises) and
        ``sim.score``."""
        specs = [make_episode(n, self.speed_kmh, seed=s) for n in self.scenarios for s in self.seeds]
        trace = run_episodes(specs, controller)
        ms = trace.all_metrics()
        k = len(self.seeds)
        out = {f"sim.distance_{SHORT.get(n, n)}": float(np.mean([m.distance_m for m in ms[i * k:(i + 1) * k]]))
               for i, n in enumerate(self.scenarios)}
        dev = max(m.deviation_deg for m in ms)
        lock = float(np.mean([m.lockup for m in ms]))
        rel = float(np.mean([m.distance_m / s.ideal_distance_m() for m, s in zip(ms, specs, strict=True)]))
        out |= {"sim.deviation_max": dev, "sim.lockup_share": lock,
                "sim.lock_time": float(np.mean([m.lock_time_s for m in ms])),
                "sim.return": float(np.mean([episode_return(trace, i) for i in range(len(specs))])),
                "sim.objective": float(np.mean([episode_return(trace, i, self.heading_weight,
                                                               math.radians(self.heading_tolerance_deg),
                                                               self.slip_band) for i in range(len(specs))])),
                "sim.score": rel + lock + max(0.0, dev - 1.0)}
        return out

    @classmethod
    def of(cls, cfg: PolicyConfig) -> SimCheck:
        """The check a policy configuration asks for: its speed and seeds, its training reward's heading term and
        slip band."""
        t = cfg.train
        return cls(cfg.check_speed_kmh, tuple(cfg.check_seeds), heading_weight=t.heading_weight,
                   heading_tolerance_deg=t.heading_tolerance_deg, slip_band=tuple(t.slip_band))

    def policy(self, policy: Policy) -> dict[str, float]:
        return self.run(PolicyController(policy))

    def baseline(self, name: str) -> dict[str, float]:
        """The same check for a named simulator controller (``rule``, ``no_control``, ``abs``)."""
        return self.run(make_controller(name))


def target(scores: dict[str, dict[str, float]], policy: str = "policy",
           to_beat: tuple[str, ...] = ("rule", "no_control")) -> dict[str, float]:
    """The policy issue's acceptance test on the check's numbers: per surface, ``target.<surface>`` is 1.0 when
    ``policy`` stops shorter (m) than every controller in ``to_beat``, else 0.0; ``target.met`` when it does on all
    of them; ``target.margin_<surface>`` (m, positive = shorter than the best of them). Deviation does not enter:
    on split friction ``rule`` and ``no_control`` spin the car (``bench/rule_family.py``), read it beside the
    score."""
    out: dict[str, float] = {}
    surfaces = [k.removeprefix("sim.distance_") for k in scores[policy] if k.startswith("sim.distance_")]
    for s in surfaces:
        margin = min(scores[b][f"sim.distance_{s}"] for b in to_beat) - scores[policy][f"sim.distance_{s}"]
        out[f"target.margin_{s}"] = margin
        out[f"target.{s}"] = float(margin > 0)
    out["target.met"] = float(all(out[f"target.{s}"] for s in surfaces))
    return out


def bar_score(rec: dict[str, float], ref: dict[str, float], max_deviation_deg: float = 1.5) -> float:
    """The ABS bar (``pipeline/evaluate/bar.py``) as one number on the check's records (lower is better): the
    worst distance ratio to the reference ``ref`` (``abs``'s check) over the surfaces; a run with a lock-up or a
    deviation beyond ``max_deviation_deg`` breaks the bar, whatever the distance, so each adds 1 (as much as
    doubling the distance) plus the lock-up share and every degree beyond. Below 1.05: the bar holds on the
    check; the selection criterion that weighs each surface by ``abs``, not by the friction limit."""
    surfaces = [k for k in ref if k.startswith("sim.distance_")]
    worst = max(rec[k] / ref[k] for k in surfaces)
    lock, over = rec["sim.lockup_share"], rec["sim.deviation_max"] - max_deviation_deg
    return worst + (1.0 + lock if lock > 0 else 0.0) + (1.0 + over if over > 0 else 0.0)


def episode_return(trace: Trace, i: int, heading_weight: float = 0.0, heading_tolerance_rad: float = 0.0,
                   slip_band: tuple[float, float] = SLIP_BAND) -> float:
    """The contract's reward of episode ``i`` (with slip band ``slip_band``) summed over the 50 Hz steps from brake
    onset until standstill, plus ``-heading_weight * max(0, |psi| - tolerance)`` per step (``psi`` the heading
    error integrated from the brake onset, rad: ``reward.Heading``)."""
    car = trace.sim_config.car
    obs = trace.frames[i, :trace.n_frames[i]:2]  # 100 Hz frames -> the 50 Hz control grid
    col = {c: obs[:, OBS_CHANNELS.index(c)] for c in ("v", "yaw_rate", "steer", "f_brake")}
    onset = int(np.argmax(col["f_brake"] > BRAKING_N))
    stopped = np.flatnonzero((col["v"] < 1.0) & (np.arange(len(obs)) > onset))
    end = int(stopped[0]) if len(stopped) else len(obs) - 1
    nxt = slice(onset + 1, end + 1)
    w = np.stack([obs[nxt, OBS_CHANNELS.index(c)] for c in WHEEL_SPEED_CHANNELS], axis=1)
    r = reward_terms(col["v"][nxt], col["yaw_rate"][nxt], col["steer"][nxt], w, car.steering_ratio,
                     car.wheelbase_m, band=slip_band)
    yaw_err = col["yaw_rate"] - expected_yaw_rate(col["v"], col["steer"], car.steering_ratio, car.wheelbase_m)
    psi = np.cumsum(yaw_err[nxt]) * DT_CONTROL  # after each step from the brake onset on (reward.Heading)
    return float(r["total"].sum() - heading_weight * np.clip(np.abs(psi) - heading_tolerance_rad, 0.0, None).sum())
