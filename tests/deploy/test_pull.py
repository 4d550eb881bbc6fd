"""`reinvbc pull` against the real MLflow registry (sqlite in a temp dir): alias or version -> verified bundle
with provenance; clear errors for what the registry does not have."""

import json

import mlflow
import pytest

from pipeline import tracking
from pipeline.cli import main
from pipeline.deploy.bundle import MANIFEST, load_bundle
from pipeline.deploy.pull import recorded_states
from pipeline.policy import checkpoint
from pipeline.stages.train_policy import REGISTERED_MODEL, log_and_register
from tests.conftest import SIGNALS


@pytest.fixture
def registered(mlflow_home, policy, tmp_path):
    tracking.configure(mlflow_home)
    folder = checkpoint.save(policy, tmp_path / "policy", (8, 8), {"dataset_digest": "abc"})
    with tracking.stage_run("train_policy", {}):
        version = log_and_register(folder, policy, {"dynamics_run_id": "dyn123", "dataset_digest": "abc"})
    mlflow.MlflowClient().set_registered_model_alias(REGISTERED_MODEL, "champion", str(version))
    return version


def test_pull_champion_writes_a_verified_bundle_with_provenance(registered, dataset, tmp_path, policy):
    out = tmp_path / "bundle"
    assert main(["pull", "--out", str(out), "--decoded", str(dataset), "--signals", str(SIGNALS),
                 "--states", "500"]) == 0
    m = json.loads((out / MANIFEST).read_text())
    p = m["provenance"]
    assert p["version"] == registered and "champion" in p["aliases"] and p["dynamics_run_id"] == "dyn123"
    assert p["dataset_digest"] == "abc" and p["model_run_id"] and p["git_commit"]
    assert all(v["ok"] and v["n_states"] == 500 for v in m["verification"])
    _, rt = load_bundle(out)
    states = recorded_states(dataset, 20, 50, seed=3)
    assert (rt.act(states) == policy.act(states)).all()


def test_pull_by_version_and_the_errors(registered, dataset, tmp_path):
    assert main(["pull", "--version", str(registered), "--out", str(tmp_path / "v"), "--decoded", str(dataset),
                 "--signals", str(SIGNALS), "--states", "100"]) == 0
    assert main(["pull", "--alias", "nope", "--out", str(tmp_path / "x"), "--decoded", str(dataset),
                 "--signals", str(SIGNALS)]) == 2
    assert main(["pull", "--version", "99", "--out", str(tmp_path / "y"), "--decoded", str(dataset),
                 "--signals", str(SIGNALS)]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
