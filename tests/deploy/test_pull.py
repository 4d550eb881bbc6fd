"""`reinvbc pull` against the real MLflow registry (sqlite in a temp dir): alias or version -> verified bundle
with provenance; clear errors for what the registry does not have (listing what it has); a version that did not
pass promotion only with --force."""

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
    client = mlflow.MlflowClient()
    client.set_registered_model_alias(REGISTERED_MODEL, "champion", str(version))
    client.set_model_version_tag(REGISTERED_MODEL, str(version), "promotion", "champion")  # as evaluate promotes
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


def _err_line(capsys) -> str:
    """The one error line of the last command (no traceback)."""
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err.strip()


def _versions(policy_version: int, tags: dict[int, dict[str, str]]) -> None:
    """Versions 2.. of the registered policy (the same files, so their hashes hold), and ``tags`` set per
    version (None: the tag removed)."""
    client = mlflow.MlflowClient()
    first = client.get_model_version(REGISTERED_MODEL, str(policy_version))
    digests = {k: v for k, v in first.tags.items() if k.endswith("_sha256")}
    while int(max(client.search_model_versions(f"name = '{REGISTERED_MODEL}'"), key=lambda v: int(v.version))
              .version) < max(tags):
        mlflow.register_model(first.source, REGISTERED_MODEL, tags=digests)
    for v, t in tags.items():
        for k, val in t.items():
            if val is None:
                client.delete_model_version_tag(REGISTERED_MODEL, str(v), k)
            else:
                client.set_model_version_tag(REGISTERED_MODEL, str(v), k, val)


def test_a_missing_alias_lists_the_aliases_and_the_versions_with_their_promotion(registered, dataset, tmp_path,
                                                                                   capsys):
    client = mlflow.MlflowClient()
    _versions(registered, {1: {"promotion": "rejected"}, 2: {"promotion": "challenger", "promotion_reason": "x"},
                           3: {}})
    client.delete_registered_model_alias(REGISTERED_MODEL, "champion")
    client.set_registered_model_alias(REGISTERED_MODEL, "challenger", "2")
    capsys.readouterr()
    args = ["--out", str(tmp_path / "b"), "--decoded", str(dataset), "--signals", str(SIGNALS)]
    assert main(["pull", *args]) == 2  # the default alias, champion, which no version reached
    line = _err_line(capsys)
    assert "no reinvbc-policy alias 'champion' (no version has passed promotion yet)" in line
    assert "aliases challenger -> 2; versions 3 (never evaluated), 2 (challenger), 1 (rejected)" in line
    assert main(["pull", "--version", "7", *args]) == 2
    assert "no reinvbc-policy version 7" in (line := _err_line(capsys)) and "challenger -> 2" in line
    assert not (tmp_path / "b").exists()


def test_a_version_that_did_not_pass_promotion_is_pulled_only_with_force(registered, dataset, tmp_path, capsys):
    reason = "locks a wheel on high_to_low_straight"
    _versions(registered, {1: {"promotion": "challenger", "promotion_reason": reason}, 2: {}})
    mlflow.MlflowClient().set_registered_model_alias(REGISTERED_MODEL, "challenger", "1")
    capsys.readouterr()
    out = tmp_path / "b"
    args = ["--out", str(out), "--decoded", str(dataset), "--signals", str(SIGNALS), "--states", "100"]
    assert main(["pull", "--alias", "challenger", *args]) == 2
    line = _err_line(capsys)
    assert f"reinvbc-policy version 1 is not promoted (promotion: challenger: {reason})" in line
    assert "pass --force" in line and not out.exists()
    assert main(["pull", "--version", "2", *args]) == 2
    assert "version 2 is not promoted (promotion: never evaluated)" in _err_line(capsys)
    assert main(["pull", "--alias", "challenger", "--force", *args]) == 0
    cap = capsys.readouterr()
    warning = [ln for ln in cap.err.splitlines() if "WARNING" in ln]
    assert len(warning) == 1 and reason in warning[0] and warning[0].startswith("reinvbc pull: WARNING: ")
    assert "promotion: challenger" in cap.out
    p = json.loads((out / MANIFEST).read_text())["provenance"]
    assert p["promotion"] == "challenger" and p["promotion_reason"] == reason and reason in p["pulled_unpromoted"]


def test_pull_outside_a_project_says_where_the_registry_should_be(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("REINVBC_HOME", str(tmp_path))
    assert main(["pull", "--out", str(tmp_path / "b")]) == 2
    assert f"no registry at {tmp_path / 'mlflow.db'}" in _err_line(capsys) and not (tmp_path / "mlflow.db").exists()


def test_a_champion_alias_taken_back_names_the_versions_promoted_earlier(registered, dataset, tmp_path, capsys):
    """A champion that failed its re-evaluation loses the alias; the version promoted before keeps its tag."""
    mlflow.MlflowClient().delete_registered_model_alias(REGISTERED_MODEL, "champion")
    assert main(["pull", "--out", str(tmp_path / "b"), "--decoded", str(dataset), "--signals", str(SIGNALS)]) == 2
    line = _err_line(capsys)
    assert f"no {REGISTERED_MODEL} alias 'champion' (no version holds it now; promoted earlier: {registered})" in line
    assert f"has no alias; versions {registered} (champion)" in line
