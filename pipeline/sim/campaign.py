"""The data-collection campaign of the paper: controllers × surfaces × runs, with run-to-run variation.

Paper, "Data Collection": a rule-based and a random policy each collect six runs (five train, one validation)
on high-, low- and split-friction straights at 40 km/h — 36 runs. Every run differs a little, as on a real
track: initial speed, pedal force, friction level, pre-roll length and its own sensor-noise seed, all drawn
from one seeded generator so the same parameters give the same campaign.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.names import CONTROLLER_NAMES, SCENARIO_NAMES, TRACK_NAMES
from pipeline.schema import FOLDER_NAME, param
from pipeline.sim.scenarios import HIL_RIG, TEST_TRACK, EpisodeSpec, Track, make_episode, scenario

TRACKS: dict[str, Track] = {"test_track": TEST_TRACK, "hil_rig": HIL_RIG}


@dataclass(frozen=True)
class CampaignParams:
    """What a campaign varies (speeds km/h, forces N, times s)."""

    name: str = param("paper36", pattern=FOLDER_NAME, describe="a folder name under data/raw (no path)")
    controllers: tuple[str, ...] = param(("rule", "random"), choices=CONTROLLER_NAMES, min_len=1)
    scenarios: tuple[str, ...] = param(("high_adhesion_straight", "low_adhesion_straight", "split_friction_straight"),
                                       choices=SCENARIO_NAMES, min_len=1)
    runs_per_cell: int = param(6, ge=1)
    val_runs_per_cell: int = param(1, ge=0)  #: of them validation (fewer than ``runs_per_cell``)
    speed_kmh: float = param(40.0, gt=0.0)
    speed_jitter_kmh: float = param(1.5, ge=0.0)  #: uniform +- around ``speed_kmh``
    pedal_force_n: tuple[float, float] = param((420.0, 560.0), gt=0.0, ordered="<=")
    mu_scale: tuple[float, float] = param((0.95, 1.05), gt=0.0, ordered="<=")
    pre_roll_s: tuple[float, float] = param((0.8, 1.2), ge=0.0, ordered="<=")  #: cruising before brake onset
    track: str = param("test_track", choices=TRACK_NAMES)
    seed: int = param(0, ge=0)


@dataclass(frozen=True)
class RunPlan:
    """One planned run: its id, controller, split and the episode to simulate."""

    run_id: str
    controller: str
    split: str
    spec: EpisodeSpec


def plan_campaign(p: CampaignParams) -> list[RunPlan]:
    """Every run of the campaign, in a fixed order; the last ``val_runs_per_cell`` of each cell are validation."""
    if p.val_runs_per_cell >= p.runs_per_cell:
        raise ValueError("val_runs_per_cell must be smaller than runs_per_cell")
    track = TRACKS[p.track]
    rng = np.random.default_rng(p.seed)
    plans = []
    for controller in p.controllers:
        for name in p.scenarios:
            surface = scenario(name).surface
            for i in range(p.runs_per_cell):
                spec = make_episode(
                    name, p.speed_kmh + rng.uniform(-p.speed_jitter_kmh, p.speed_jitter_kmh), track,
                    seed=int(rng.integers(2**31)), f_brake_target=float(rng.uniform(*p.pedal_force_n)),
                    mu_scale=float(rng.uniform(*p.mu_scale)), t_brake_s=float(rng.uniform(*p.pre_roll_s)))
                split = "val" if i >= p.runs_per_cell - p.val_runs_per_cell else "train"
                plans.append(RunPlan(f"{controller}_{surface}_{i:02d}", controller, split, spec))
    return plans


def with_track(spec: EpisodeSpec, track: Track) -> EpisodeSpec:
    """The same episode on another track's surfaces (HIL rig vs test track)."""
    return make_episode(spec.scenario, spec.v0_kmh, track, seed=spec.seed, f_brake_target=spec.f_brake_target,
                        pedal_ramp_s=spec.pedal_ramp_s, t_brake_s=spec.t_brake_s, mu_scale=spec.mu_scale)
