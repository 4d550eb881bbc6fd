"""The MLflow pages a new user meets, from real stage runs on a real sqlite store (REINVBC_HOME in a temp dir):
grouped metric names, training curves denser than the check windows, run names that say what differs, a
description on every run, the dataset and the models as MLflow inputs, the evaluate run linked to the evaluated
version's model, one word for the promotion state, and metrics files of headline figures only."""

import json
import os

import mlflow
import pytest
import yaml

from pipeline import tracking
from pipeline.stages.headlines import MAX_KEYS
from pipeline.stages.registry import REGISTERED_MODEL, version_model

pytestmark = pytest.mark.slow

PARAMS = {
    "dynamics": {"hidden": 16, "fc": [16], "epochs": 2, "m": 3, "eval_every": 1, "baselines": False, "plots": 1,
                 "threads": 1, "device": "cpu"},
    "policy": {"seeds": [3, 4], "envs": 8, "iterations": 40, "warmup_iterations": 10, "eval_every": 20, "h_max": 30,
               "buffer": 2048, "hidden": [16, 16], "batch": 16, "check_seeds": [1], "threads": 1, "device": "cpu"},
    "evaluate": {"repetitions": 1, "reality_gap": False, "robustness": False, "model_gap": True,
                 "log_campaign": False},
}


@pytest.fixture(scope="module")
def chain(dataset, episodes, tmp_path_factory):
    """train_dynamics, train_policy (two seeds) and evaluate on the tiny test dataset (``episodes`` sets its splits),
    one store; the client, the runs by stage and the stages' outputs."""
    home = tmp_path_factory.mktemp("pages")
    old = os.environ.get("REINVBC_HOME")
    os.environ["REINVBC_HOME"] = str(home)
    try:
        from pipeline.stages import evaluate, train_dynamics, train_policy

        params = home / "params.yaml"
        params.write_text("# params.yaml for profile 'tiny'\n" + yaml.safe_dump(PARAMS))
        train_dynamics.run(params, dataset, home / "dynamics", home / "dynamics.json")
        result = train_policy.run(params, dataset, home / "dynamics", home / "policy", home / "policy.json")
        decision = evaluate.run(params, home / "policy", home / "eval", home / "evaluate.json",
                                dynamics=home / "dynamics")
        tracking.configure(home)
        client = mlflow.MlflowClient()
        runs = [client.get_run(r.info.run_id)  # get_run has the model inputs (search_runs leaves them out)
                for r in mlflow.search_runs(experiment_names=[tracking.EXPERIMENT], output_format="list")]
        yield client, runs, home, result, decision
    finally:
        if old is None:
            os.environ.pop("REINVBC_HOME", None)
        else:
            os.environ["REINVBC_HOME"] = old


def _by(runs, stage, seed=None):
    found = [r for r in runs if r.data.tags.get("stage") == stage and r.data.tags.get("seed") == seed]
    assert len(found) == 1, [r.info.run_name for r in runs]
    return found[0]


def test_every_metric_is_grouped_and_the_groups_say_what_they_are(chain):
    client, runs, *_ = chain
    for r in runs:
        assert r.data.metrics and all("/" in k for k in r.data.metrics), (r.info.run_name, sorted(r.data.metrics))
    groups = {r.info.run_name: {k.split("/")[0] for k in r.data.metrics} for r in runs}
    assert groups[_by(runs, "train_policy", "3").info.run_name] == {"sac", "episode", "car", "model"}
    assert groups[_by(runs, "train_policy").info.run_name] == {"policy", "abs"}
    assert groups[_by(runs, "train_dynamics").info.run_name] == {"train", "valid", "causal_gru"}
    assert {"promotion", "bar", "in_distribution", "out_of_distribution", "model_gap"} == groups[
        _by(runs, "evaluate").info.run_name]


def test_a_seed_run_has_training_curves_denser_than_its_check_windows(chain):
    client, runs, *_ = chain
    seed = _by(runs, "train_policy", "3").info.run_id
    checks = client.get_metric_history(seed, "car/score")
    assert [m.step for m in checks] == [20, 40]  # eval_every 20 of 40 iterations
    for key in ("sac/critic_loss", "sac/actor_loss", "sac/alpha", "sac/entropy", "sac/q"):
        history = client.get_metric_history(seed, key)
        assert len(history) > 2 * len(checks), key
        assert max(m.step for m in history) == 40
    assert client.get_metric_history(seed, "episode/return")  # when training episodes ended (h_max: 30 steps)
    assert len(client.get_metric_history(_by(runs, "train_dynamics").info.run_id, "train/causal_gru/nll")) == 2


def test_run_names_differ_per_stage_and_seed_and_name_the_profile(chain):
    _, runs, _, result, decision = chain
    names = [r.info.run_name for r in runs]
    assert len(set(names)) == len(names) == 5
    assert all(n.endswith("]") and "[tiny " in n for n in names)
    assert {r.data.tags.get("profile") for r in runs} == {"tiny"}  # searchable: tags.profile = 'tiny'
    assert _by(runs, "train_policy", "3").info.run_name.startswith("train_policy seed 3 [tiny ")
    assert _by(runs, "train_policy", "4").info.run_name.startswith("train_policy seed 4 [tiny ")
    assert _by(runs, "train_policy").info.run_name.startswith(f"train_policy seeds 3,4 → v{decision['version']} [tiny ")
    assert _by(runs, "train_dynamics").info.run_name.startswith("train_dynamics gru seed 0 [tiny ")
    assert _by(runs, "evaluate").info.run_name.startswith(f"evaluate policy v{decision['version']} [tiny ")


def test_every_run_has_a_description_that_says_where_its_outputs_are(chain):
    _, runs, home, *_ = chain
    notes = {r.info.run_name: r.data.tags.get(tracking.NOTE_TAG, "") for r in runs}
    assert all(len(n) > 80 for n in notes.values()), notes
    assert str(home / "policy") in notes[_by(runs, "train_policy").info.run_name]
    assert "`sac/`" in notes[_by(runs, "train_policy", "4").info.run_name]
    assert str(home / "eval") in notes[_by(runs, "evaluate").info.run_name]
    assert str(home / "dynamics") in notes[_by(runs, "train_dynamics").info.run_name]


def test_the_training_runs_read_the_dataset_and_the_models_they_use(chain):
    client, runs, home, *_ = chain
    dyn, pol = _by(runs, "train_dynamics"), _by(runs, "train_policy")
    for run in (dyn, pol):
        (inp,) = run.inputs.dataset_inputs
        assert inp.dataset.name == tracking.DATASET_NAME and run.data.tags["dataset_digest"].startswith(
            inp.dataset.digest)
        assert {t.key: t.value for t in inp.tags}["mlflow.data.context"] == "training"
    (dyn_model,) = [o.model_id for o in dyn.outputs.model_outputs]
    assert [i.model_id for i in pol.inputs.model_inputs] == [dyn_model]  # the dynamics model it trained in
    # the headline figures are the logged model's, on the dataset (MLflow adds the run's curves to the model too)
    headline = {m.key: m for m in client.get_logged_model(dyn_model).metrics if m.key.startswith("causal_gru/")}
    assert set(headline) == {k for k in dyn.data.metrics if k.startswith("causal_gru/")} != set()
    assert {m.dataset_digest for m in headline.values()} == {dyn.inputs.dataset_inputs[0].dataset.digest}
    assert "dynamics_run_id" not in pol.data.tags  # the link is MLflow's, not a tag


def test_the_evaluate_run_is_linked_to_the_model_of_the_version_it_evaluated(chain):
    client, runs, _, result, decision = chain
    ev = _by(runs, "evaluate")
    mv = client.get_model_version(REGISTERED_MODEL, str(decision["version"]))
    model_id = version_model(mv)
    assert model_id == client.get_logged_model(model_id).model_id and model_id in {
        i.model_id for i in ev.inputs.model_inputs}
    assert client.get_logged_model(model_id).source_run_id == _by(runs, "train_policy").info.run_id
    on_model = {m.key: m.value for m in client.get_logged_model(model_id).metrics if m.run_id == ev.info.run_id}
    assert on_model["promotion/score"] == pytest.approx(decision["score"])
    assert set(on_model) == set(ev.data.metrics)
    assert not {"train_policy_run_id", "dynamics_run_id"} & set(ev.data.tags)


def test_one_word_for_the_promotion_state_on_the_run_the_version_and_the_file(chain):
    client, runs, home, _, decision = chain
    ev = _by(runs, "evaluate")
    mv = client.get_model_version(REGISTERED_MODEL, str(decision["version"]))
    state = "champion" if decision["promoted"] else "challenger"
    assert ev.data.tags["promotion"] == mv.tags["promotion"] == decision["promotion"] == state
    assert ev.data.tags["promotion_reason"] == mv.tags["promotion_reason"] == decision["promotion_reason"] != ""
    assert json.loads((home / "eval" / "promotion.json").read_text())["promotion"] == state
    assert f": {state}" in (home / "eval" / "promotion.md").read_text().splitlines()[0]


def test_metrics_files_hold_headline_figures_only(chain):
    _, runs, home, result, decision = chain
    files = {name: json.loads((home / f"{name}.json").read_text()) for name in ("dynamics", "policy", "evaluate")}
    assert all(0 < len(m) <= MAX_KEYS for m in files.values()), {k: len(v) for k, v in files.items()}
    assert set(files["policy"]) < set(result)  # the stage's result keeps every key; the file the headline ones
    assert files["policy"]["policy.registered_version"] == decision["version"]
    assert {"promotion.score", "bar.met", "in_distribution.policy.lockup_runs",
            "model_gap.policy_distance_gap_m_mean_abs"} <= set(files["evaluate"])
    assert len(_by(runs, "evaluate").data.metrics) == len(files["evaluate"])
