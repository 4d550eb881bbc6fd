"""The headline figures of metrics/*.json (what `dvc metrics show` prints): a short, fixed choice per stage."""

import pytest

from pipeline.evaluate.bar import Bar
from pipeline.stages import headlines


def _run(distance, lockup=False, dev=0.3, eff=0.8):
    return {"distance_m": distance, "deviation_deg": dev, "lockup": lockup, "stopping_efficiency": eff}


def test_evaluate_figures_come_from_the_bar_rows_and_the_studies():
    runs = {"a": {"policy": [_run(10.0), _run(10.0, lockup=True)], "abs": [_run(10.0), _run(10.0)]},
            "b": {"policy": [_run(12.0, dev=2.0), _run(12.0)], "abs": [_run(10.0), _run(10.0)]}}
    rows = Bar().rows(runs)
    eff = [0.8, 0.6]
    decision = {"score": 0.7, "promoted": False}
    gap = {"a": {"distance_gap_m": -2.0}, "b": {"distance_gap_m": 1.0}}
    model_gap = {"in_distribution/a/policy/onset_0ms": {"distance_gap_m": 3.0},
                 "in_distribution/a/policy/onset_300ms": {"distance_gap_m": 9.0},
                 "in_distribution/a/abs/onset_0ms": {"distance_gap_m": 9.0}}
    robust = [{"distance_ratio": 1.1}, {"distance_ratio": 0.9}]
    out = headlines.evaluate({"in_distribution": (rows, eff)}, {"met": False, "stretch": None}, decision, gap,
                             model_gap, robust)
    assert out == pytest.approx({
        "promotion.score": 0.7, "promotion.promoted": 0.0, "bar.met": 0.0, "bar.stretch": 0.0,
        "in_distribution.policy.distance_vs_abs_mean": 1.1, "in_distribution.policy.distance_vs_abs_worst": 1.2,
        "in_distribution.policy.within_bar": 1.0, "in_distribution.policy.lockup_runs": 1.0,
        "in_distribution.policy.deviation_max_deg": 2.0, "in_distribution.policy.efficiency_mean": 0.7,
        "reality_gap.distance_gap_m_mean_abs": 1.5, "model_gap.policy_distance_gap_m_mean_abs": 3.0,
        "robustness.distance_ratio_worst": 1.1, "robustness.distance_ratio_mean": 1.0})


def test_training_figures_are_a_subset_of_the_stage_results():
    results = {"causal_gru": {"normalised_rmse@full": 1.0, "final_speed_error_kmh": 2.0, "stop_time_error_s": 0.1,
                              "speed.mae@full": 5.0, "closed_loop.high.ax_model": -7.0,
                              "closed_loop.high.ax_model_p10": -8.0, "closed_loop.high.draws": 8.0,
                              "closed_loop_check.rule.high.distance_ratio": 0.9,
                              "closed_loop_check.rule.high.lock_model": 0.5, "closed_loop_check.error": 0.15},
               "mlp_ensemble": {"normalised_rmse@full": 3.0, "final_speed_error_kmh": 4.0}}
    assert headlines.dynamics(results) == {
        "causal_gru.normalised_rmse@full": 1.0, "causal_gru.final_speed_error_kmh": 2.0,
        "causal_gru.stop_time_error_s": 0.1, "causal_gru.closed_loop.high.ax_model": -7.0,
        "causal_gru.closed_loop_check.rule.high.distance_ratio": 0.9, "causal_gru.closed_loop_check.error": 0.15,
        "mlp_ensemble.normalised_rmse@full": 3.0}
    result = {"policy.sim.bar": 1.1, "policy.sim.objective": 3.0, "policy.target.met": 0.0,
              "policy.target.margin_high": -0.5, "rule.sim.distance_high": 9.0, "abs.sim.distance_high": 8.0,
              "abs.sim.bar": 1.0, "policy.registered_version": 2.0}
    assert headlines.policy(result) == {"policy.sim.bar": 1.1, "policy.target.met": 0.0,
                                        "policy.target.margin_high": -0.5, "abs.sim.distance_high": 8.0,
                                        "policy.registered_version": 2.0}


def test_more_than_the_limit_is_a_bug_not_a_wide_table():
    with pytest.raises(ValueError, match="26 headline figures, more than 25"):
        headlines.policy({f"policy.target.margin_s{i}": 0.0 for i in range(26)})
