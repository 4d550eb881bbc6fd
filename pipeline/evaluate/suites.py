"""The test suites of the paper's Results section, run in the simulator: in-distribution (40 km/h on the three
straights) and out-of-distribution (the 7 scenarios at their own speeds), each controller in one batch, with
``repetitions`` noise seeds per scenario, on one :class:`~pipeline.evaluate.variants.Variant` of car and track.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.contract import DT_CONTROL, OBS_CHANNELS, WHEELS
from pipeline.evaluate.variants import TEST_TRACK_VARIANT, Variant
from pipeline.sim.controllers import Controller
from pipeline.sim.runner import Trace, run_episodes
from pipeline.sim.scenarios import (
    CATALOGUE,
    IN_DISTRIBUTION,
    IN_DISTRIBUTION_SPEED_KMH,
    EpisodeSpec,
    make_episode,
    scenario,
)
from pipeline.sim.simulator import TRUTH_CHANNELS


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


@dataclass
class SuiteRun:
    """What one suite produced: per-run metrics, and each controller's recorded batch (episodes scenario-major,
    repetition-minor: episode ``i`` is scenario ``i // repetitions``, repetition ``i % repetitions``)."""

    suite: Suite
    variant: Variant
    repetitions: int
    results: Results
    traces: dict[str, Trace]

    def episode(self, scenario_name: str, rep: int) -> int:
        """Index into the traces of one scenario's repetition."""
        return self.suite.scenarios.index(scenario_name) * self.repetitions + rep

    def frame(self) -> pd.DataFrame:
        """Every episode of every controller on the 50 Hz control grid, long format: ``suite, variant, scenario,
        controller, repetition, t`` (s from the episode start), the 18 measured channels (contract units), the
        true position ``x, y`` (m) and heading ``psi`` (rad), and the valve codes ``u_<wheel>`` applied from t."""
        parts = []
        for name, tr in self.traces.items():
            for sc in self.suite.scenarios:
                for rep in range(self.repetitions):
                    i = self.episode(sc, rep)
                    n = min((int(tr.n_frames[i]) + 1) // 2, tr.commands.shape[1])
                    df = pd.DataFrame(tr.frames[i, : 2 * n : 2].astype(np.float32), columns=list(OBS_CHANNELS))
                    for c in ("x", "y", "psi"):
                        df[c] = tr.truth[i, : 2 * n : 2, TRUTH_CHANNELS.index(c)].astype(np.float32)
                    for j, w in enumerate(WHEELS):
                        df[f"u_{w}"] = tr.commands[i, :n, j].astype(np.int8)
                    df.insert(0, "t", (np.arange(n) * DT_CONTROL).astype(np.float32))
                    for k, v in (("repetition", rep), ("controller", name), ("scenario", sc),
                                 ("variant", self.variant.name), ("suite", self.suite.name)):
                        df.insert(0, k, v)
                    parts.append(df)
        out = pd.concat(parts, ignore_index=True)
        for k in ("suite", "variant", "scenario", "controller"):
            out[k] = out[k].astype("category")
        return out


def suite_specs(suite: Suite, repetitions: int, seed: int, variant: Variant = TEST_TRACK_VARIANT
                ) -> list[EpisodeSpec]:
    """The episodes of a suite: every scenario x repetition, seeds ``seed * 1000 + rep`` (the same seeds on every
    variant, so variants differ only by what they change)."""
    if repetitions < 1:
        raise ValueError("repetitions must be >= 1")
    return [variant.apply(make_episode(sc, suite.speed(sc), variant.track, seed=seed * 1000 + rep))
            for sc in suite.scenarios for rep in range(repetitions)]


def run_suite(suite: Suite, controllers: Mapping[str, Controller], repetitions: int, seed: int,
              variant: Variant = TEST_TRACK_VARIANT) -> SuiteRun:
    """Every controller on every scenario of ``suite``, ``repetitions`` noise seeds each (the same seeds for
    every controller), metrics from ground truth (``BrakingMetrics.as_dict()``)."""
    specs = suite_specs(suite, repetitions, seed, variant)
    config = variant.sim_config()
    out: Results = {sc: {} for sc in suite.scenarios}
    traces = {}
    for name, ctl in controllers.items():
        traces[name] = trace = run_episodes(specs, ctl, config)
        ms = trace.all_metrics()
        for i, sc in enumerate(suite.scenarios):
            out[sc][name] = [m.as_dict() for m in ms[i * repetitions:(i + 1) * repetitions]]
    return SuiteRun(suite, variant, repetitions, out, traces)
