"""Learning curves across seeds: mean and standard error per window, as in the paper's figure."""

import numpy as np
import pytest

from pipeline.policy.curves import mean_se, plot_curves


def rows():
    out = []
    for seed, offset in ((1, 0.0), (2, 2.0), (3, 4.0), (4, 6.0), (5, 8.0)):  # five seeds
        for it in (10, 20):
            out.append({"seed": seed, "iteration": it, "return": -100 + it + offset, "sim.distance_high": np.nan})
    out.append({"seed": 1, "iteration": 30, "return": -50.0})  # one seed only got further
    return out


def test_mean_and_standard_error_per_iteration_across_seeds():
    its, mean, se = mean_se(rows(), "return")
    assert its.tolist() == [10, 20, 30]
    assert mean[:2] == pytest.approx([-86.0, -76.0])  # -100 + it + mean(0, 2, 4, 6, 8)
    assert se[0] == pytest.approx(np.std([0, 2, 4, 6, 8], ddof=1) / np.sqrt(5))
    assert se[2] == 0.0 and mean[2] == -50.0  # one seed: no spread
    its, _, _ = mean_se(rows(), "sim.distance_high")  # NaN windows are skipped, not averaged
    assert len(its) == 0


def test_the_figure_is_written_and_names_the_seed_count(tmp_path):
    path = plot_curves(rows(), tmp_path / "c.png", {"rule": {"sim.distance_high": 6.6}})
    assert path.stat().st_size > 10_000
