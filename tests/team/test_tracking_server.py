"""The pipeline, `reinvbc pull` and `reinvbc ui` against a real tracking server on a real PostgreSQL
(``tests/team/conftest.py`` starts both on 127.0.0.1 and runs the tiny pipeline against them): every run, artefact,
registry version, alias and promotion goes to the server and nothing to the project folder, and two pipelines
registering at the same time lose nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import mlflow
import pytest

from pipeline.policy import checkpoint
from pipeline.stages.registry import PROMOTION_TAG, REGISTERED_MODEL
from tests.conftest import run_ok

pytestmark = pytest.mark.slow

STAGES = {"collect", "decode", "train_dynamics", "train_policy", "evaluate"}


def _client(uri: str) -> mlflow.MlflowClient:
    return mlflow.MlflowClient(tracking_uri=uri, registry_uri=uri)


def _versions(client: mlflow.MlflowClient) -> dict[int, object]:
    return {int(v.version): client.get_model_version(REGISTERED_MODEL, v.version)
            for v in client.search_model_versions(f"name = '{REGISTERED_MODEL}'")}


def test_every_stage_logs_to_the_server_and_nothing_to_the_project_folder(team_project):
    dst, _, uri, folder = team_project
    assert not (dst / "mlflow.db").exists() and not (dst / "mlruns").exists()
    client = _client(uri)
    exp = client.get_experiment_by_name("reinvbc")
    assert exp.artifact_location.startswith("mlflow-artifacts:")  # the server stores and serves the artefacts
    runs = client.search_runs([exp.experiment_id])
    assert {r.data.tags.get("stage") for r in runs} == STAGES
    assert all(r.info.status == "FINISHED" for r in runs)
    # the registered policy's files are on the server's side, byte for byte the stage's output
    (mv,) = _versions(client).values()
    assert {k: mv.tags[k] for k in checkpoint.DIGESTS} == checkpoint.digests(dst / "data" / "policy")
    stored = list((folder / "artifacts").rglob(checkpoint.WEIGHTS))
    assert stored and any(checkpoint.digests(p.parent) == checkpoint.digests(dst / "data" / "policy") for p in stored)
    # the evaluation's verdict is the version's, with its alias
    promotion = json.loads((dst / "metrics" / "evaluate.json").read_text())
    state = mv.tags[PROMOTION_TAG]
    assert state in ("champion", "challenger") and client.get_model_version_by_alias(REGISTERED_MODEL, state).version \
        == mv.version
    assert state in (dst / "data" / "eval" / "promotion.md").read_text() and promotion


def test_pull_through_the_server_gives_the_verified_bundle(team_project, tmp_path):
    dst, env, uri, _ = team_project
    state = _client(uri).get_model_version(REGISTERED_MODEL, "1").tags[PROMOTION_TAG]
    out = run_ok(["reinvbc", "pull", "--alias", state, "--force", "--out", str(tmp_path / "bundle")], dst, env)
    assert "onnx equals torch" in out and "torchscript equals torch" in out
    manifest = json.loads((tmp_path / "bundle" / "bundle.json").read_text())
    assert manifest["registered"]["version"] == 1 and state in manifest["provenance"]["aliases"]


def test_make_ui_opens_the_servers_pages_and_starts_nothing(team_project):
    dst, env, uri, _ = team_project
    out = run_ok(["reinvbc", "ui"], dst, env, timeout=60)
    assert f"{uri}/#/experiments/" in out and "nothing was started here" in out
    assert not (dst / "mlflow.db").exists()
    bad = subprocess.run(["reinvbc", "ui"], cwd=dst, env={**env, "MLFLOW_TRACKING_URI": "htp:/127.0.0.1:5000"},
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "not a tracking server" in bad.stderr


def test_two_pipelines_at_once_lose_nothing_and_register_distinct_versions(team_project, tmp_path):
    dst, env, uri, _ = team_project
    client = _client(uri)
    before = _versions(client)
    mates = {}
    for seed in (4, 5):  # two teammates' copies, each with its own policy seed
        mate = tmp_path / f"mate{seed}"
        shutil.copytree(dst, mate, symlinks=True)
        params = (mate / "params.yaml").read_text()
        assert "  seeds:\n  - 3\n" in params
        (mate / "params.yaml").write_text(params.replace("  seeds:\n  - 3\n", f"  seeds:\n  - {seed}\n"))
        mates[seed] = mate
    procs = {seed: subprocess.Popen(["dvc", "repro", "train_policy"], cwd=mate, env={**env, "PYTHONPATH": str(mate)},
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for seed, mate in mates.items()}
    outs = {seed: p.communicate(timeout=1200)[0] for seed, p in procs.items()}
    assert all(p.returncode == 0 for p in procs.values()), outs
    after = _versions(client)
    new = {n: mv for n, mv in after.items() if n not in before}
    assert len(new) == 2 and set(before) <= set(after)  # two more, none lost or overwritten
    by_seed = {}
    for mv in new.values():
        run = client.get_run(mv.tags["train_policy_run_id"])
        assert run.info.status == "FINISHED"
        by_seed[json.loads(run.data.params["policy.seeds"])[0]] = mv
    assert set(by_seed) == {4, 5}
    for seed, mv in by_seed.items():  # each version holds its own pipeline's policy, and it downloads
        assert {k: mv.tags[k] for k in checkpoint.DIGESTS} == checkpoint.digests(mates[seed] / "data" / "policy")
        mlflow.set_tracking_uri(uri)
        local = mlflow.artifacts.download_artifacts(artifact_uri=f"models:/{REGISTERED_MODEL}/{mv.version}",
                                                    dst_path=str(tmp_path / f"v{mv.version}"))
        folders = sorted((p.parent for p in Path(local).rglob(checkpoint.WEIGHTS)), key=lambda p: len(p.parts))
        assert checkpoint.digests(folders[0]) == checkpoint.digests(mates[seed] / "data" / "policy")


def test_reinvbc_server_prints_the_switch_serves_and_stops_both_keeping_the_data():
    import signal
    import tempfile
    import time
    import urllib.request

    from tests.team.conftest import free_port, need_postgres

    need_postgres()
    folder = Path(tempfile.mkdtemp(prefix="reinvbc-server-"))
    folder.chmod(0o755)
    port, pg_port = free_port(), free_port()
    cmd = ["reinvbc", "server", "--dir", str(folder), "--port", str(port), "--pg-port", str(pg_port), "--workers", "1"]
    try:
        for start in (1, 2):  # the second start reuses the cluster and the artefact folder
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            lines = []
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline and not any("export MLFLOW_TRACKING_URI" in x for x in lines):
                line = proc.stdout.readline()
                assert line or proc.poll() is None, f"start {start}: exited early: {''.join(lines)}"
                lines.append(line)
            assert f"  export MLFLOW_TRACKING_URI=http://127.0.0.1:{port}\n" in lines
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=10) as r:
                assert r.status == 200
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=120)
            assert proc.returncode == 0 and "reinvbc server: stopped" in err
            assert not (folder / "postgres" / "postmaster.pid").exists()  # PostgreSQL stopped too
            assert (folder / "postgres" / "PG_VERSION").is_file() and (folder / "artifacts").is_dir()
    finally:
        from pipeline.server import Postgres

        Postgres(folder / "postgres", pg_port).stop()
        shutil.rmtree(folder, ignore_errors=True)
