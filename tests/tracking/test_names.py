"""MLflow metric names grouped with "/" (one mapping, pipeline/metric_names.py) and run names that say what differs
(pipeline/run_names.py)."""

import mlflow
import pytest

from pipeline import tracking
from pipeline.metric_names import mlflow_name, mlflow_names
from pipeline.run_names import params_digest, profile_of, run_name


@pytest.mark.parametrize(("key", "group", "name"), [
    ("critic_loss", None, "sac/critic_loss"), ("alpha", None, "sac/alpha"), ("q", None, "sac/q"),
    ("return", None, "episode/return"), ("reward_slip", None, "episode/reward_slip"),
    ("length", None, "episode/length"),
    ("sim.distance_high", None, "car/distance_high"), ("model.total", None, "model/total"),
    ("policy.sim.bar", None, "policy/car/bar"), ("abs.sim.distance_low", None, "abs/car/distance_low"),
    ("causal_gru.speed.rmse@full", None, "causal_gru/speed/rmse_at_full"),
    ("train.causal_gru.nll", None, "train/causal_gru/nll"), ("n_runs", "campaign", "campaign/n_runs"),
    ("rule.high.distance_m", "campaign", "rule/high/distance_m"), ("logs", "quality", "quality/logs"),
    ("in_distribution.policy.lockup_runs", None, "in_distribution/policy/lockup_runs"),
    ("simulated", None, "simulated"),  # "sim" is renamed as a whole segment only
])
def test_dotted_keys_map_to_grouped_names(key, group, name):
    assert mlflow_name(key, group) == name


def test_two_keys_that_would_share_a_name_are_refused():
    with pytest.raises(ValueError, match="'car.x' and another key both map to 'car/x'"):
        mlflow_names({"sim.x": 1.0, "car.x": 2.0})


def test_log_metrics_logs_the_grouped_names_and_returns_them(mlflow_home):
    exp = tracking.configure()
    with mlflow.start_run(experiment_id=exp) as run:
        logged = tracking.log_metrics({"sim.score": 1, "critic_loss": 0.5, "n_runs": 8}, step=3, group="campaign")
    assert logged == {"car/score": 1.0, "sac/critic_loss": 0.5, "campaign/n_runs": 8.0}
    client = mlflow.MlflowClient()
    assert set(client.get_run(run.info.run_id).data.metrics) == set(logged)
    assert [m.step for m in client.get_metric_history(run.info.run_id, "car/score")] == [3]


def test_run_names_say_stage_what_profile_and_params(tmp_path):
    plain, tiny = tmp_path / "params.yaml", tmp_path / "tiny.yaml"
    plain.write_text("policy:\n  envs: 8\n")
    tiny.write_text("# params.yaml for profile 'tiny'\npolicy:\n  envs: 8\n")
    section = {"envs": 8, "seeds": [3, 4]}
    digest = params_digest(section)
    assert len(digest) == 6 and digest == params_digest({"seeds": [3, 4], "envs": 8})  # order does not matter
    assert digest != params_digest({"envs": 9, "seeds": [3, 4]})
    assert profile_of(plain) == "default" and profile_of(tiny) == "tiny" and profile_of(tmp_path / "no") == "default"
    assert run_name("train_policy", "seed 3", tiny, section) == f"train_policy seed 3 [tiny {digest}]"
    assert run_name("evaluate", "", plain, section) == f"evaluate [default {digest}]"
