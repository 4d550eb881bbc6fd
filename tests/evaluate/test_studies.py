"""The evaluation studies: variants change the car as they say, the gap and robustness tables compute what they
claim on known inputs, and the model-vs-car comparison is exact for a model that replays the car."""

import numpy as np
import pytest
import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.dynamics.env import onset_index
from pipeline.evaluate.gap import gap_markdown, platform_gap
from pipeline.evaluate.model_gap import distance_to_stop, grid_episodes, model_vs_sim
from pipeline.evaluate.robustness import robustness_csv, robustness_markdown, robustness_rows
from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST, Suite, SuiteRun, run_suite
from pipeline.evaluate.tables import read_paper
from pipeline.evaluate.variants import (
    HIL_RIG_VARIANT,
    ROBUSTNESS,
    TEST_TRACK_VARIANT,
    Variant,
    on_platform,
    platform,
)
from pipeline.sim.controllers import make_controller
from tests.conftest import SHARED
from tests.replay import Replay

ONE = Suite("one", ("high_adhesion_straight",), 40.0)


@pytest.fixture(scope="module")
def abs_runs():
    """abs at 40 km/h on high friction, nominal and under three variants (one run each)."""
    vs = {v.name: v for v in ROBUSTNESS}
    names = ("nominal", "mass_plus_300kg", "mu_minus_15pct", "delay_40ms")
    return {n: run_suite(ONE, {"abs": make_controller("abs")}, 1, 5, vs[n]) for n in names}


def test_variants_change_the_car_as_named(abs_runs):
    nominal = abs_runs["nominal"]
    spec = nominal.traces["abs"].specs[0]
    assert nominal.traces["abs"].sim_config.car.mass == 1630.0
    assert abs_runs["mass_plus_300kg"].traces["abs"].sim_config.car.mass == 1930.0
    low = abs_runs["mu_minus_15pct"].traces["abs"].specs[0]
    assert low.mu_scale == pytest.approx(0.85 * spec.mu_scale)
    assert low.ideal_distance_m() == pytest.approx(spec.ideal_distance_m() / 0.85, rel=1e-6)  # d = v^2 / (2 mu g)
    d = {n: r.results["high_adhesion_straight"]["abs"][0]["distance_m"] for n, r in abs_runs.items()}
    assert d["mu_minus_15pct"] > 1.08 * d["nominal"]  # less grip, longer stop
    assert d["delay_40ms"] > d["nominal"]  # abs reacts late to the wheels it sees


def test_sensor_delay_variant_delays_the_measured_wheel_speed(abs_runs):
    def lag(run):
        tr = run.traces["abs"]
        n = int(tr.n_frames[0])
        meas, true = tr.channel("w_fl", truth=False)[0, :n], tr.channel("w_fl")[0, :n]
        shifts = range(0, 10)
        return min(shifts, key=lambda k: np.mean((meas[k:] - true[:n - k]) ** 2))  # in 10 ms frames

    assert lag(abs_runs["delay_40ms"]) - lag(abs_runs["nominal"]) == 4


def test_platforms_are_the_rig_and_the_track():
    assert platform("hil_rig") is HIL_RIG_VARIANT and platform("test_track") is TEST_TRACK_VARIANT
    assert HIL_RIG_VARIANT.track.low == "ice" and TEST_TRACK_VARIANT.track.low == "wet_basalt"
    assert HIL_RIG_VARIANT.sim_config().sensors.noise_scale == 0.5
    with pytest.raises(KeyError, match="known"):
        platform("moon")
    assert Variant("x", extra_delay_s=0.02).sim_config().sensors.extra_delay == 0.02


def test_robustness_variants_keep_the_platform_they_perturb():
    delay = next(v for v in ROBUSTNESS if v.name == "delay_20ms")
    on_rig = on_platform(delay, HIL_RIG_VARIANT)
    assert on_rig.track == HIL_RIG_VARIANT.track and on_rig.noise_scale == 0.5 and on_rig.extra_delay_s == 0.02
    noise = on_platform(next(v for v in ROBUSTNESS if v.name == "noise_x2"), HIL_RIG_VARIANT)
    assert noise.noise_scale == 1.0 and noise.name == "noise_x2"
    assert on_platform(delay, TEST_TRACK_VARIANT) == delay


def _run(results, suite=ONE, variant=TEST_TRACK_VARIANT):
    return SuiteRun(suite, variant, 2, results, {})


def m(d, dev, lock=False):
    return {"distance_m": d, "deviation_deg": dev, "lockup": lock, "lock_time_s": 0.0, "stopping_efficiency": 0.8}


def test_platform_gap_is_track_minus_rig_with_the_papers_figures():
    sc = "high_adhesion_straight"
    rig = _run({sc: {"policy": [m(30, 0.1), m(32, 0.3)]}}, OUT_OF_DIST)
    track = _run({sc: {"policy": [m(40, 1.0), m(42, 2.0, True)]}}, OUT_OF_DIST)
    rig.suite = track.suite = Suite("t", (sc,))
    g = platform_gap(rig, track)[sc]
    assert (g["distance_rig_m"], g["distance_track_m"], g["distance_gap_m"]) == (31, 41, 10)
    assert g["deviation_gap_deg"] == pytest.approx(1.3) and g["lockup_track"] == 1.0 and g["speed_kmh"] == 100
    paper = SHARED / "reference" / "paper-tables.csv"  # ../shared: absent in a bare clone
    text = gap_markdown({sc: g}, read_paper(paper) if paper.is_file() else {})
    assert "| 31.0 | 41.0 | +10.0 |" in text
    if paper.is_file():
        assert "34.9 / 47.7 | +12.8" in text  # paper: HIL vs real car
    other = _run({sc: {"policy": [m(1, 1)]}}, Suite("u", ("low_adhesion_straight",)))
    with pytest.raises(ValueError, match="same scenarios"):
        platform_gap(rig, other)


def test_robustness_rows_compare_policy_with_abs():
    runs = {"nominal": _run({"high_adhesion_straight": {"policy": [m(9, 1), m(11, 1)], "abs": [m(8, 0.1)] * 2}}),
            "noise_x2": _run({"high_adhesion_straight": {"policy": [m(12, 2, True)] * 2, "abs": [m(8, 0.2)] * 2}})}
    rows = robustness_rows(runs)
    assert [r["case"] for r in rows] == ["nominal/high_adhesion_straight", "noise_x2/high_adhesion_straight"]
    assert rows[0]["distance_ratio"] == pytest.approx(10 / 8) and rows[1]["policy_lockup"] == 1.0
    assert "| noise_x2 | high_adhesion_straight | 12.00 | 8.00 | 1.50 |" in robustness_markdown(rows)
    assert robustness_csv(rows).splitlines()[0].startswith("case,variant,scenario,policy_distance_m")


def test_distance_to_stop_on_a_constant_deceleration():
    t = np.arange(0, 3, 0.02)
    v = np.maximum(10.0 - 5.0 * t, 0.0) * 3.6  # 10 m/s at 5 m/s^2: 10 m in 2 s; below 1 km/h after 1.944 s
    d, ts = distance_to_stop(v)
    assert d == pytest.approx(10.0, abs=0.01) and ts == pytest.approx((10 - 1 / 3.6) / 5, abs=0.02)
    assert distance_to_stop(np.full(5, 30.0))[1] == pytest.approx(0.08)  # never stops: all of it


def test_model_vs_sim_is_exact_for_a_model_that_replays_the_car():
    run = run_suite(IN_DIST, {"policy": make_controller("abs")}, 2, 3)
    tr = run.traces["policy"]
    data = grid_episodes(tr)
    n = len(data)
    assert n == 6 and data.obs.shape[2] == len(OBS_CHANNELS) and int(data.length[0]) <= data.obs.shape[1]
    t0 = onset_index(data.obs, 20)
    assert torch.all(data.obs[torch.arange(n), t0, OBS_CHANNELS.index("f_brake")] > 30)
    assert torch.all(data.obs[torch.arange(n), t0 - 1, OBS_CHANNELS.index("f_brake")] <= 30)
    act = lambda w: torch.full((len(w), 4), 3)  # noqa: E731
    asked: list[int] = []

    def make(k):
        asked.append(k)
        return act

    for later in (0, 15):
        rows = model_vs_sim(Replay(data.obs, 20), tr, make, 20, after_onset_steps=later)
        for r in rows:
            assert r["distance_model_m"] == pytest.approx(r["distance_sim_m"], abs=1e-6)
            assert r["v_rmse_kmh"] == pytest.approx(0.0, abs=1e-6) and r["w_rmse_kmh"] == pytest.approx(0, abs=1e-6)
    assert asked == [2, 2, 2] * 2  # one act function per surface group: its two runs
    rows = model_vs_sim(Replay(data.obs, 20), tr, make, 20)
    assert all(r["lock_sim"] == r["lock_model"] == 0.0 for r in rows)  # abs locks no wheel, nor does its replay
    assert all(r["decel_model_mps2"] == pytest.approx(r["decel_sim_mps2"]) and r["decel_sim_mps2"] > 3 for r in rows)
    asked.clear()
    thrice = model_vs_sim(Replay(data.obs, 20), tr, make, 20, draws=3)  # means over draws of the right runs
    assert asked == [6, 6, 6] and all(a == pytest.approx(b) for a, b in zip(thrice, rows, strict=True))
    # the car's distance from onset matches the braking metrics' distance (same stop, grid vs 100 Hz truth)
    for sc in IN_DIST.scenarios:
        for k in range(2):
            assert rows[run.episode(sc, k)]["distance_sim_m"] == pytest.approx(
                run.results[sc]["policy"][k]["distance_m"], rel=0.08)
    locking = run_suite(IN_DIST, {"policy": make_controller("no_control")}, 1, 3).traces["policy"]
    rows = model_vs_sim(Replay(grid_episodes(locking).obs, 20), locking, lambda k: act, 20)
    assert all(r["lock_sim"] == r["lock_model"] == 1.0 for r in rows)  # no_control locks on every surface


def test_suite_frame_holds_every_episode_on_the_grid():
    run = run_suite(ONE, {"abs": make_controller("abs"), "no_control": make_controller("no_control")}, 2, 9)
    df = run.frame()
    assert set(df["controller"]) == {"abs", "no_control"} and set(df["repetition"]) == {0, 1}
    assert {"t", "v", "w_fl", "p_rr", "x", "y", "psi", "u_fl", "u_rr"} <= set(df.columns)
    one = df[(df["controller"] == "abs") & (df["repetition"] == 1)]
    assert np.allclose(np.diff(one["t"]), 0.02, atol=1e-5)
    assert one["v"].iloc[0] == pytest.approx(40, abs=0.5) and one["v"].iloc[-1] < 1.0
    assert set(df[df["controller"] == "no_control"]["u_fl"]) == {3}
