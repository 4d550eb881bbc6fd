"""The scenario catalogue: the paper's in-distribution and out-of-distribution braking tests, parameterised.

In-distribution (data collection and the paper's bar chart): 40 km/h on high-, low- and split-friction
straights. Out-of-distribution (paper Table ``hil_out``): seven scenarios at their own speeds. A scenario plus
a speed, a seed and run-to-run variation makes an :class:`EpisodeSpec`, which the simulator runs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from pipeline.contract import KMH_PER_MS
from pipeline.sim.road import RoadLayout, Segment


@dataclass(frozen=True)
class Track:
    """Which catalogue surfaces play "high" and "low" adhesion (the test track vs the HIL rig differ)."""

    high: str = "dry_asphalt"
    low: str = "wet_basalt"


TEST_TRACK = Track()
HIL_RIG = Track(high="dry_concrete", low="ice")


@dataclass(frozen=True)
class Scenario:
    """A named braking test. Surfaces by role; stations relative to the brake-onset point (m)."""

    name: str
    surface: str  #: high | low | split | high_to_low | low_to_high
    ood_speed_kmh: float  #: the paper's braking speed in the out-of-distribution table
    curve_radius_m: float = 0.0  #: 0 = straight; positive = left-hand curve
    jump_after_onset_m: float = 8.0  #: where the friction changes, for jump scenarios

    def layout(self, track: Track, onset_station_m: float) -> RoadLayout:
        """The road for one episode whose brake onset happens at ``onset_station_m``."""
        hi, lo = track.high, track.low
        jump = onset_station_m + self.jump_after_onset_m
        segments = {
            "high": (Segment(0.0, hi, hi),),
            "low": (Segment(0.0, lo, lo),),
            "split": (Segment(0.0, hi, lo),),  # left wheels on high, right wheels on low friction
            "high_to_low": (Segment(0.0, hi, hi), Segment(jump, lo, lo)),
            "low_to_high": (Segment(0.0, lo, lo), Segment(jump, hi, hi)),
        }[self.surface]
        kappa = 1.0 / self.curve_radius_m if self.curve_radius_m else 0.0
        return RoadLayout(segments, curvature=kappa)


CATALOGUE: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("high_adhesion_straight", "high", 100.0),
        Scenario("low_adhesion_straight", "low", 55.0),
        Scenario("split_friction_straight", "split", 60.0),
        Scenario("high_to_low_straight", "high_to_low", 45.0),
        Scenario("low_to_high_straight", "low_to_high", 45.0),
        Scenario("high_adhesion_curve", "high", 30.0, curve_radius_m=40.0),
        Scenario("split_friction_curve", "split", 30.0, curve_radius_m=40.0),
    )
}
IN_DISTRIBUTION: tuple[str, ...] = ("high_adhesion_straight", "low_adhesion_straight", "split_friction_straight")
IN_DISTRIBUTION_SPEED_KMH = 40.0


def scenario(name: str) -> Scenario:
    """Look a scenario up by name, with a clear error listing the catalogue."""
    try:
        return CATALOGUE[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(CATALOGUE)}") from None


@dataclass(frozen=True)
class EpisodeSpec:
    """One braking run: everything the simulator needs, and nothing random left to draw."""

    scenario: str
    v0_kmh: float
    layout: RoadLayout
    surface: str
    seed: int = 0
    f_brake_target: float = 500.0  #: pedal force of the emergency stop (N)
    pedal_ramp_s: float = 0.2  #: time to reach it (s)
    t_brake_s: float = 0.6  #: pre-roll before brake onset (s)
    mu_scale: float = 1.0  #: scales the friction curves of this run (run-to-run variation)

    @property
    def onset_station_m(self) -> float:
        return self.v0_kmh / KMH_PER_MS * self.t_brake_s

    def ideal_distance_m(self) -> float:
        """Friction-limit stopping distance from brake onset (m): the reference of stopping efficiency."""
        return self.layout.ideal_stopping_distance(self.v0_kmh / KMH_PER_MS, self.onset_station_m,
                                                   self.mu_scale)


def make_episode(name: str, v0_kmh: float | None = None, track: Track = TEST_TRACK, **overrides: float
                 ) -> EpisodeSpec:
    """An :class:`EpisodeSpec` for a catalogue scenario (speed defaults to its OOD speed)."""
    sc = scenario(name)
    v0 = sc.ood_speed_kmh if v0_kmh is None else float(v0_kmh)
    spec = EpisodeSpec(sc.name, v0, RoadLayout((Segment(0.0, track.high, track.high),)), sc.surface)
    spec = replace(spec, **overrides)
    return replace(spec, layout=sc.layout(track, spec.onset_station_m))
