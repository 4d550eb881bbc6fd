"""`dvc repro` of the collect stage on the tiny profile, in a temporary copy of the repository."""

import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import run_ok as _sh
from tests.conftest import tiny_project

pytestmark = pytest.mark.slow


def yaml_params(dst: Path) -> dict:
    """The copy's ``params.yaml``."""
    import yaml

    return yaml.safe_load((dst / "params.yaml").read_text())


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every path under ``root`` with its bytes (None for a folder)."""
    return {str(p.relative_to(root)): (None if p.is_dir() else p.read_bytes()) for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A git repository holding a copy of this project's files, on the tiny profile."""
    dst = tmp_path_factory.mktemp("e2e") / "proj"
    return dst, tiny_project(dst)


def test_dvc_repro_collect_writes_logs_metrics_and_an_mlflow_run(project):
    dst, env = project
    _sh(["dvc", "repro", "collect"], dst, env)
    camp = dst / "data" / "raw" / "tiny"
    logs = sorted(camp.glob("*.blf"))
    assert len(logs) == 2 * 2 * 2  # controllers x scenarios x runs
    sheets = [json.loads(p.with_name(p.name + ".json").read_text()) for p in logs]
    assert {s["split"] for s in sheets} == {"train", "val"}
    for log, sheet in zip(logs, sheets, strict=True):
        assert sheet["log_sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()
        assert sheet["v0_kmh"] == pytest.approx(40, abs=1.5)
    metrics = json.loads((dst / "metrics" / "collect.json").read_text())
    assert metrics["n_runs"] == 8 and metrics["n_frames"] > 8 * 1000
    assert not list(camp.glob(".partial*"))

    con = sqlite3.connect(dst / "mlflow.db")
    (run_id, status, name), = con.execute("select run_uuid, status, name from runs").fetchall()
    assert status == "FINISHED" and name.startswith("collect tiny [tiny ")  # campaign, profile, params digest
    tags = dict(con.execute("select key, value from tags where run_uuid = ?", (run_id,)).fetchall())
    params = dict(con.execute("select key, value from params where run_uuid = ?", (run_id,)).fetchall())
    assert tags["stage"] == "collect" and len(tags["git_commit"]) >= 40
    assert "8 runs" in tags["mlflow.note.content"] and "data/raw/tiny" in tags["mlflow.note.content"]
    metrics = dict(con.execute("select key, value from metrics where run_uuid = ?", (run_id,)).fetchall())
    assert metrics["campaign/n_runs"] == 8 and "rule/high/distance_m" in metrics
    assert params["collect.campaign"] == "tiny" and params["collect.runs_per_cell"] == "2"
    assert list((dst / "mlruns").rglob("run_sheets/*.json"))

    # unchanged inputs: nothing reruns, outputs stay byte-identical
    before = {p.name: p.read_bytes() for p in logs}
    out = _sh(["dvc", "repro", "collect"], dst, env)
    assert "didn't change" in out or "up to date" in out.lower()
    assert {p.name: p.read_bytes() for p in sorted(camp.glob("*.blf"))} == before


def test_same_params_give_the_same_logs(project, tmp_path):
    dst, env = project
    _sh(["reinvbc", "collect", "--out", str(tmp_path / "a"), "--metrics", str(tmp_path / "a.json")], dst,
        {**env, "REINVBC_HOME": str(tmp_path)})
    _sh(["reinvbc", "collect", "--out", str(tmp_path / "b"), "--metrics", str(tmp_path / "b.json")], dst,
        {**env, "REINVBC_HOME": str(tmp_path)})
    a = sorted((tmp_path / "a" / "tiny").iterdir())
    b = sorted((tmp_path / "b" / "tiny").iterdir())
    assert [p.name for p in a] == [p.name for p in b]
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes(), pa.name


def test_dvc_repro_decode_builds_the_dataset_and_tracks_it(project):
    dst, env = project
    _sh(["dvc", "repro", "decode"], dst, env)
    import pandas as pd

    out = dst / "data" / "decoded"
    manifest = pd.read_parquet(out / "manifest.parquet")
    assert len(manifest) == 8 and set(manifest["split"]) == {"train", "val"}
    assert list(manifest.columns[:13]) == ["episode_id", "source_file", "source_sha256", "vehicle", "scenario",
                                           "surface", "v0_kmh", "controller", "seed", "split", "campaign",
                                           "n_samples", "quality_flags"]
    assert all((out / p).is_file() for p in manifest["path"])
    metrics = json.loads((dst / "metrics" / "decode.json").read_text())
    assert metrics == {**metrics, "logs": 8, "accepted": 8, "quarantined": 0, "episodes": 8}
    assert "8 logs: 8 accepted" in (out / "quality.md").read_text()

    con = sqlite3.connect(dst / "mlflow.db")
    runs = dict(con.execute("select t.value, r.run_uuid from runs r join tags t on t.run_uuid = r.run_uuid "
                            "where t.key = 'stage'").fetchall())
    assert set(runs) == {"collect", "decode"}
    (name, digest), = con.execute("select name, digest from datasets").fetchall()
    tags = dict(con.execute("select key, value from tags where run_uuid = ?", (runs["decode"],)).fetchall())
    assert name == "reinvbc-decoded" and tags["dataset_digest"].startswith(digest)
    metrics = dict(con.execute("select key, value from metrics where run_uuid = ?", (runs["decode"],)).fetchall())
    assert metrics == {"quality/logs": 8, "quality/accepted": 8, "quality/warnings": 0, "quality/quarantined": 0,
                       "quality/episodes": 8, "quality/frames": metrics["quality/frames"]}  # per log: the artefact
    assert "up to date" in _sh(["dvc", "status", "decode"], dst, env).lower()


def test_dvc_repro_train_dynamics_tiny_logs_a_loadable_model(project):
    dst, env = project
    _sh(["dvc", "repro", "train_dynamics"], dst, env)
    out = dst / "data" / "dynamics"
    results = json.loads((out / "validation.json").read_text())
    # the default's physics graph, with the paper's GRU graph beside it
    assert set(results) == {"causal_gru", "paper_gru", "gru_one_step", "mlp_ensemble"}
    assert "| metric | causal_gru | paper_gru (paper's graph) | gru_one_step | mlp_ensemble |" in (
        out / "validation.md").read_text()
    # the closed-loop check from the brake onset, on the validation runs recorded with `rule` (one per surface)
    loop = {k for k in results["causal_gru"] if k.startswith("closed_loop.")}
    assert {k.split(".")[1] for k in loop} == {"high", "split"} and "Closed loop from the brake onset" in (
        out / "validation.md").read_text()
    headline = json.loads((dst / "metrics" / "dynamics.json").read_text())
    assert "causal_gru.closed_loop.split.ax_model" in headline
    assert {"causal_gru.closed_loop_check.rule.high.distance_ratio", "causal_gru.closed_loop_check.error"} <= set(
        headline)  # the recorded rule runs braked again in the model, as first-class metrics
    assert list((out / "plots").glob("rollout_*.png")) and (out / "horizon_errors.csv").is_file()

    from pipeline.dynamics.checkpoint import load

    model = load(out)  # weights_only load
    assert model.cfg.hidden == 32 and model.cfg.physics and model.cfg.sensor_lag  # tiny over the default
    history = json.loads((out / "config.json").read_text())["history"]
    assert [r.get("kept") for r in history].count(1.0) == 1  # picked by the closed loop within 10 % of the best
    picked = next(r for r in history if r.get("kept"))
    assert picked["val_rollout_error"] <= 1.1 * min(r["val_rollout_error"] for r in history if "val_rollout_error" in r)

    import mlflow
    import numpy as np

    mlflow.set_tracking_uri(f"sqlite:///{dst / 'mlflow.db'}")
    run = mlflow.search_runs(experiment_names=["reinvbc"], filter_string="tags.stage = 'train_dynamics'",
                             output_format="list")[0]
    assert run.data.tags["dataset_digest"] and run.data.metrics["causal_gru/normalised_rmse_at_full"] > 0
    seed = yaml_params(dst)["dynamics"]["seed"]
    assert run.info.run_name.startswith(f"train_dynamics physics seed {seed} [tiny ")
    assert [d.dataset.name for d in mlflow.MlflowClient().get_run(run.info.run_id).inputs.dataset_inputs] == [
        "reinvbc-decoded"]
    pyfunc = mlflow.pyfunc.load_model(f"runs:/{run.info.run_id}/dynamics_model")
    window = np.zeros((2, 20, 18), np.float32)
    window[..., 0] = 40.0
    pred = pyfunc.predict({"window": window, "u": np.full((2, 4), 3, np.int64),
                           "driver_next": np.zeros((2, 18), np.float32)})
    assert pred.shape == (2, 18) and np.isfinite(pred).all()


def test_a_failing_stage_keeps_its_outputs(project):
    """Outputs are `persist: true` and written atomically: a stage that fails leaves the previous good outputs byte
    for byte (DVC would delete them first otherwise), and `dvc status` says the stage must run again. (The same
    params giving the same bytes: tests/hostile/test_interrupts.py for train_dynamics, the killed train_policy
    below for train_policy through `dvc repro`.)"""
    dst, env = project
    data, metrics = dst / "data" / "dynamics", dst / "metrics" / "dynamics.json"
    before, before_metrics, lock = _tree(data), metrics.read_bytes(), (dst / "dvc.lock").read_bytes()
    assert "mlflow_run_id" not in json.loads((data / "config.json").read_text())
    params = (dst / "params.yaml").read_text()
    import yaml

    bad = yaml.safe_load(params)
    bad["dynamics"]["h"] = 0
    (dst / "params.yaml").write_text(yaml.safe_dump(bad, sort_keys=False))
    try:
        res = subprocess.run(["dvc", "repro", "train_dynamics"], cwd=dst, env=env, capture_output=True, text=True,
                             timeout=600)
        status = _sh(["dvc", "status", "train_dynamics"], dst, env)
    finally:
        (dst / "params.yaml").write_text(params)
    assert res.returncode != 0 and "failed to reproduce 'train_dynamics'" in res.stdout + res.stderr
    assert "dynamics.h" in res.stdout + res.stderr
    assert _tree(data) == before and metrics.read_bytes() == before_metrics
    assert (dst / "dvc.lock").read_bytes() == lock and not list(data.parent.glob(".dynamics.*"))
    assert "train_dynamics:" in status and "changed deps" in status and "modified:" in status
    # the params fixed, the stage is up to date again: the outputs on disk are what dvc.lock records
    assert "didn't change" in _sh(["dvc", "repro", "train_dynamics"], dst, env)
    assert _tree(data) == before and (dst / "dvc.lock").read_bytes() == lock
    _sh(["dvc", "repro", "--force", "--single-item", "train_dynamics"], dst, env)
    assert _tree(data) == before and metrics.read_bytes() == before_metrics
    assert (dst / "dvc.lock").read_bytes() == lock
    assert "up to date" in _sh(["dvc", "status", "train_dynamics"], dst, env).lower()


def _running(db: Path) -> int:
    """How many runs of the store are RUNNING (read while another process writes it)."""
    con = sqlite3.connect(db, timeout=30)
    try:
        return con.execute("select count(*) from runs where status = 'RUNNING'").fetchone()[0]
    finally:
        con.close()


def test_dvc_repro_train_policy_tiny_registers_a_policy_version(project):
    dst, env = project
    _sh(["dvc", "repro", "train_policy"], dst, env)
    out = dst / "data" / "policy"
    from pipeline.policy import checkpoint

    policy = checkpoint.load(out)  # weights_only load
    cfg = checkpoint.read_config(out)
    assert cfg["selected_by"] == "bar" and cfg["h"] == 20 and cfg["hidden"] == [32, 32]
    assert checkpoint.load(out / "by_model_return").h == 20
    rows = (out / "learning_curves.csv").read_text().splitlines()
    assert rows[0].startswith("seed,iteration,critic_loss") and len(rows) == 1 + 2  # 60 iterations / 30
    # "best by model return" is the best window by the deterministic policy's return from the fixed starts
    import csv

    curves = list(csv.DictReader((out / "learning_curves.csv").open()))
    by_model = checkpoint.read_config(out / "by_model_return")
    best = max(curves, key=lambda r: float(r["model.total"]))
    assert by_model["iteration"] == int(best["iteration"])
    assert by_model["model_return"] == pytest.approx(float(best["model.total"]))
    # the written policy is the best window by the ABS bar on the check (policy.output: bar)
    assert cfg["sim_bar"] == pytest.approx(min(float(r["sim.bar"]) for r in curves))
    checks = json.loads((out / "checks.json").read_text())
    assert set(checks) == {"rule", "no_control", "abs", "policy"}
    assert checks["abs"]["sim.lockup_share"] == 0 and checks["no_control"]["sim.lockup_share"] == 1
    assert all(c["model.length"] > 0 for c in checks.values())
    to_beat = min(checks["rule"]["sim.distance_high"], checks["no_control"]["sim.distance_high"])
    assert checks["policy"]["target.margin_high"] == pytest.approx(to_beat - checks["policy"]["sim.distance_high"])
    assert "Shorter than both rule and no_control" in (out / "checks.md").read_text()
    metrics = json.loads((dst / "metrics" / "policy.json").read_text())
    assert metrics["policy.target.met"] in (0.0, 1.0)
    assert metrics["policy.registered_version"] == 1

    import mlflow
    import numpy as np

    mlflow.set_tracking_uri(f"sqlite:///{dst / 'mlflow.db'}")
    client = mlflow.MlflowClient()
    version = client.get_model_version("reinvbc-policy", "1")
    dyn = mlflow.search_runs(experiment_names=["reinvbc"], filter_string="tags.stage = 'train_dynamics'",
                             output_format="list")[0]
    assert version.tags["dynamics_run_id"] == dyn.info.run_id
    assert version.tags["dataset_digest"] == dyn.data.tags["dataset_digest"]
    run = client.get_run(version.run_id)
    assert run.data.tags["stage"] == "train_policy"
    history = client.get_metric_history(version.run_id, "policy/car/score")
    assert len(history) == 1 and run.info.run_name.startswith("train_policy seeds 3 → v1 [tiny ")
    nested = mlflow.search_runs(experiment_names=["reinvbc"], filter_string="tags.seed = '3'", output_format="list")
    assert nested[0].info.run_name.startswith("train_policy seed 3 [tiny ")
    # the training curves every few updates (tiny: every 6 iterations), the checks every window (2 of them)
    assert len(client.get_metric_history(nested[0].info.run_id, "sac/critic_loss")) == 9
    assert len(client.get_metric_history(nested[0].info.run_id, "car/score")) == 2
    window = np.zeros((3, 20, 18), np.float32)
    window[..., 0] = 40.0
    codes = mlflow.pyfunc.load_model("models:/reinvbc-policy/1").predict({"window": window})
    assert np.array_equal(codes, policy.act(window)) and codes.shape == (3, 4)
    assert "up to date" in _sh(["dvc", "status", "train_policy"], dst, env).lower()
    assert not {"run_id", "dynamics_run_id", "mlflow_run_id"} & set(cfg) and not (out / "registry.json").exists()
    assert cfg["dynamics_sha256"] == dyn.data.tags["weights_sha256"]

    # SIGKILL to `dvc repro` and the stage while the stage writes: the outputs stay as they were
    before, before_metrics = _tree(dst / "data"), (dst / "metrics" / "policy.json").read_bytes()
    lock = (dst / "dvc.lock").read_bytes()
    proc = subprocess.Popen(["dvc", "repro", "--force", "--single-item", "train_policy"], cwd=dst, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not (list((dst / "data").glob(".policy.*.partial")) and _running(dst / "mlflow.db") == 2):
            assert proc.poll() is None and time.monotonic() < deadline, "the stage ended before it could be killed"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    partial, = (dst / "data").glob(".policy.*.partial")
    killed = {r.info.run_id for r in mlflow.search_runs(experiment_names=["reinvbc"], output_format="list",
                                                         filter_string="attributes.status = 'RUNNING'")}
    assert len(killed) == 2
    assert {k: v for k, v in _tree(dst / "data").items() if not k.startswith(partial.name)} == before
    assert (dst / "metrics" / "policy.json").read_bytes() == before_metrics
    assert "up to date" in _sh(["dvc", "status", "train_policy"], dst, env).lower()

    # the next start cleans up after the killed one; the same inputs give the same bytes and the same version
    log = _sh(["dvc", "repro", "--force", "--single-item", "train_policy"], dst, env)
    assert f"reinvbc: removed {partial} (left by an interrupted run)" in log
    assert _tree(dst / "data") == before and (dst / "metrics" / "policy.json").read_bytes() == before_metrics
    assert (dst / "dvc.lock").read_bytes() == lock  # the same hashes: evaluate will not rerun for it
    for run_id in killed:
        run = client.get_run(run_id)
        assert run.info.status == "FAILED" and "ended without closing the run (killed or crashed)" in \
            run.data.tags["reinvbc.failed_reason"]
    assert len(client.search_model_versions("name='reinvbc-policy'")) == 1
    newest = mlflow.search_runs(experiment_names=["reinvbc"], output_format="list", filter_string=(
        "tags.stage = 'train_policy' and attributes.status = 'FINISHED'"))
    newest = [r for r in newest if "seed" not in r.data.tags][0]  # the parent run (its seeds' runs: tag seed)
    assert newest.data.tags["registered_version"] == "1" and newest.data.tags["registered_by_run"] == version.run_id


def test_dvc_repro_evaluate_tiny_writes_tables_and_gates_the_policy(project):
    dst, env = project
    _sh(["dvc", "repro", "evaluate"], dst, env)
    out = dst / "data" / "eval"
    ood = (out / "out_of_distribution.md").read_text().splitlines()
    assert len(ood) == 2 + 7 and "| policy distance (m) |" in ood[0] and "| no_control efficiency |" in ood[0]
    assert len((out / "in_distribution.md").read_text().splitlines()) == 2 + 3
    results = json.loads((out / "results.json").read_text())
    assert set(results["out_of_distribution"]["high_adhesion_straight"]) == {"policy", "abs", "rule", "no_control"}
    assert results["out_of_distribution"]["high_adhesion_straight"]["abs"][0]["v0_kmh"] == pytest.approx(100, abs=1)
    assert not any(r["lockup"] for r in results["in_distribution"]["low_adhesion_straight"]["abs"])
    assert all(r["lockup"] for r in results["in_distribution"]["high_adhesion_straight"]["no_control"])
    metrics = json.loads((dst / "metrics" / "evaluate.json").read_text())
    assert metrics["in_distribution.policy.lockup_runs"] == sum(
        r["lockup"] for row in results["in_distribution"].values() for r in row["policy"])
    decision = json.loads((out / "promotion.json").read_text())

    import mlflow

    mlflow.set_tracking_uri(f"sqlite:///{dst / 'mlflow.db'}")
    client = mlflow.MlflowClient()
    newest = max(int(v.version) for v in client.search_model_versions("name='reinvbc-policy'"))
    assert decision["version"] == newest
    assert str(client.get_model_version_by_alias("reinvbc-policy", "challenger").version) == str(newest)
    # a 60-iteration policy locks wheels: the gate keeps it from champion, with the reasons written down
    assert not decision["promoted"] and any("lock-up" in r for r in decision["reasons"])
    run = mlflow.search_runs(experiment_names=["reinvbc"], filter_string="tags.stage = 'evaluate'",
                             output_format="list")[0]
    assert run.data.tags["policy_version"] == str(newest) and run.data.tags["dataset_digest"]
    assert run.data.metrics["promotion/promoted"] == 0.0 and run.info.run_name.startswith(f"evaluate policy v{newest} ")
    assert run.data.tags["promotion"] == decision["promotion"] == "challenger"
    assert client.get_model_version("reinvbc-policy", str(newest)).tags["promotion"] == "challenger"
    assert len(run.data.metrics) <= 25  # the headline figures; the tables are artefacts
    assert {"results.json", "in_distribution.csv", "model_gap.csv"} <= {
        f.path for f in client.list_artifacts(run.info.run_id)}
    # the studies: reality gap (7 OOD scenarios), model-vs-car gap (10 scenarios x 2 starts for the policy, abs and
    # rule in distribution from the onset), robustness sweep
    assert len((out / "reality_gap.md").read_text().split("\n\n")[0].splitlines()) == 2 + 7
    assert len((out / "model_gap.csv").read_text().splitlines()) == 1 + 2 * 10 + 2 * 3
    import csv

    gaps = {r["scenario"]: r for r in csv.DictReader((out / "model_gap.csv").open())}
    assert 0.0 <= float(gaps["in_distribution/high_adhesion_straight/rule/onset_0ms"]["lock_model"]) <= 1.0
    assert len((out / "robustness.csv").read_text().splitlines()) == 1 + 7 * 3
    robust = {r["case"]: r for r in csv.DictReader((out / "robustness.csv").open())}
    assert float(robust["delay_40ms/split_friction_straight"]["distance_ratio"]) > 0
    assert metrics["robustness.distance_ratio_worst"] == pytest.approx(max(
        float(r["distance_ratio"]) for r in robust.values()), abs=1e-3)
    assert metrics["reality_gap.distance_gap_m_mean_abs"] >= 0 and "model_gap.policy_distance_gap_m_mean_abs" in metrics
    # every metrics file holds headline figures only: `dvc metrics show` stays readable
    assert all(len(json.loads(f.read_text())) <= 25 for f in (dst / "metrics").glob("*.json"))
    import pandas as pd

    eps = pd.read_parquet(out / "episodes" / "out_of_distribution.parquet")
    assert set(eps["controller"]) == {"policy", "abs", "rule", "no_control"} and eps["scenario"].nunique() == 7
    assert len(list((out / "timeseries" / "in_distribution").glob("*.png"))) == 3 * 2
    assert (out / "in_distribution.png").stat().st_size > 10_000
    camp = json.loads((out / "campaign" / "campaign.json").read_text())
    assert camp["campaign"] == f"policy_v{newest}" and len(camp["runs"]) == 3
    plots = _sh(["dvc", "plots", "show", "--json"], dst, env)
    assert "robustness.csv" in plots and "reality_gap.csv" in plots
    assert "up to date" in _sh(["dvc", "status"], dst, env).lower()  # the whole chain is reproduced


def test_second_iteration_adds_the_policys_runs_and_retrains_the_chain(project):
    """The paper's loop: the evaluation's runs join the dataset (reinvbc iterate), `dvc repro` decodes both
    campaigns and retrains the dynamics model and the policy, and evaluates the next version."""
    dst, env = project
    import mlflow

    mlflow.set_tracking_uri(f"sqlite:///{dst / 'mlflow.db'}")
    client = mlflow.MlflowClient()
    before = max(int(v.version) for v in client.search_model_versions("name='reinvbc-policy'"))
    digest_before = json.loads((dst / "data" / "policy" / "config.json").read_text())["dataset_digest"]
    _sh(["reinvbc", "iterate"], dst, env)
    name = f"policy_v{before}"
    raw = dst / "data" / "raw"
    assert (raw / f"{name}.dvc").is_file() and (raw / name / "campaign.json").is_file()
    import yaml

    assert yaml.safe_load((dst / "params.yaml").read_text())["decode"]["extra_campaigns"] == [name]
    status = _sh(["dvc", "status"], dst, env)
    assert "decode" in status and "changed deps" in status
    _sh(["dvc", "repro"], dst, env)
    import pandas as pd

    man = pd.read_parquet(dst / "data" / "decoded" / "manifest.parquet")
    assert set(man["campaign"]) == {"tiny", name} and (man["controller"] == f"reinvbc-policy/{before}").sum() == 3
    assert json.loads((dst / "metrics" / "decode.json").read_text())["episodes"] == 8 + 3
    version = json.loads((dst / "metrics" / "policy.json").read_text())["policy.registered_version"]
    assert version == before + 1
    assert json.loads((dst / "data" / "policy" / "config.json").read_text())["dataset_digest"] != digest_before
    decision = json.loads((dst / "data" / "eval" / "promotion.json").read_text())
    assert decision["version"] == before + 1
    assert json.loads((dst / "data" / "eval" / "campaign" / "campaign.json").read_text())["campaign"] == \
        f"policy_v{before + 1}"
    assert "up to date" in _sh(["dvc", "status"], dst, env).lower()


def test_pull_the_pipelines_policy_and_brake_with_it_over_the_bus(project):
    """Deployment from the pipeline's own registry: pull the newest version (the challenger), bundle, SIL run with
    a fault; the bundle's provenance names the training runs."""
    dst, env = project
    pull = ["reinvbc", "pull", "--alias", "challenger", "--out", "deploy/challenger", "--states", "500"]
    refused = subprocess.run(pull, cwd=dst, env=env, capture_output=True, text=True, timeout=600)
    # a 60-iteration policy is a challenger (evaluate's tag and reason on the version): pulled only when forced
    assert refused.returncode != 0 and "is not promoted (promotion: challenger: " in refused.stderr
    out = _sh([*pull, "--force"], dst, env)
    assert "is not promoted (promotion: challenger" in out and "pulled anyway (--force)" in out
    assert "onnx equals torch on 500 recorded states" in out
    manifest = json.loads((dst / "deploy" / "challenger" / "bundle.json").read_text())
    assert manifest["provenance"]["version"] == json.loads((dst / "metrics" / "policy.json").read_text())[
        "policy.registered_version"]
    assert manifest["provenance"]["dataset_digest"] == json.loads((dst / "data" / "policy" / "config.json")
                                                                  .read_text())["dataset_digest"]
    out = _sh(["reinvbc", "sil", "--bundle", "deploy/challenger", "--fault", "silence:0.5"], dst, env)
    assert "over the bus" in out and "-> safe mode: stale" in out  # the SIL wording of pipeline/deploy (H3)
