"""The test suites of the paper's Results section, run in the simulator: in-distribution (40 km/h on the three
straights) and out-of-distribution (the 7 scenarios at their own speeds), each controller in one batch, with
``repetitions`` noise seeds per scenario.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pipeline.sim.controllers import Controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import (
    CATALOGUE,
    IN_DISTRIBUTION,
    IN_DISTRIBUTION_SPEED_KMH,
    TEST_TRACK,
    Track,
    make_episode,
    scenario,
)


@dataclass(frozen=True)
class Suite:
    name: str
    scenarios: tuple[str, ...]
    speed_kmh: float | None = None  #: None: each scenario's out-of-distribution speed

    def speed(self, name: str) -> float:
        """km/h of ``name`` in this suite."""
        return scenario(name).ood_speed_kmh if self.speed_kmh is None else self.speed_kmh


IN_DIST = Suite("in_distribution", IN_DISTRIBUTION, IN_DISTRIBUTION_SPEED_KMH)
OUT_OF_DIST = Suite("out_of_distribution", tuple(CATALOGUE))

Results = dict[str, dict[str, list[dict]]]  #: scenario -> controller -> per-repetition metrics


def run_suite(suite: Suite, controllers: Mapping[str, Controller], repetitions: int, seed: int,
              track: Track = TEST_TRACK) -> Results:
    """Every controller on every scenario of ``suite``, ``repetitions`` noise seeds each (the same seeds for
    every controller), metrics from ground truth (``BrakingMetrics.as_dict()``)."""
    if repetitions < 1:
        raise ValueError("repetitions must be >= 1")
    specs = [make_episode(sc, suite.speed(sc), track, seed=seed * 1000 + rep)
             for sc in suite.scenarios for rep in range(repetitions)]
    out: Results = {sc: {} for sc in suite.scenarios}
    for name, ctl in controllers.items():
        ms = run_episodes(specs, ctl).all_metrics()
        for i, sc in enumerate(suite.scenarios):
            out[sc][name] = [m.as_dict() for m in ms[i * repetitions:(i + 1) * repetitions]]
    return out
