"""Interrupted stages: a real process killed with SIGKILL mid-write leaves temps and RUNNING MLflow runs; the next
start of a stage removes that stage's stale temps (only those, and only when no live process writes beside them)
and marks the dead process's runs FAILED. The killed-`dvc repro train_policy` case is in tests/e2e."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT

#: a stand-in for a stage, with the project's own helpers: claims its outputs, opens a stage run and a nested
#: (per-seed) run, writes into the atomic folder, says it is ready, and waits to be killed
WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from pipeline import recovery, tracking
    from pipeline.fileio import atomic_dir
    out, ready = Path(sys.argv[1]), Path(sys.argv[2])
    with recovery.claim(out), tracking.stage_run("train_policy", {"policy": {"seeds": [1]}}) as parent, \\
            atomic_dir(out) as tmp, tracking.nested_run("train_policy.seed1", parent, {"seed": "1"}):
        (tmp / "policy.pt").write_bytes(b"half a policy")
        ready.write_text("ready")
        time.sleep(300)
""")


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every path under ``root`` with its bytes (None for a folder)."""
    return {str(p.relative_to(root)): (None if p.is_dir() else p.read_bytes()) for p in sorted(root.rglob("*"))}


def _start_writer(out: Path, ready: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(out), str(ready)], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)}, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the writer did not get ready: {proc.communicate()[1]}")
        time.sleep(0.1)
    return proc


def _runs(home: Path) -> dict[str, tuple[str, dict[str, str]]]:
    """run name -> (status, tags) in the store under ``home``."""
    import mlflow

    mlflow.set_tracking_uri(f"sqlite:///{home / 'mlflow.db'}")
    return {r.info.run_name: (r.info.status, r.data.tags)
            for r in mlflow.search_runs(experiment_names=["reinvbc"], output_format="list")}


def test_a_killed_stage_leaves_nothing_behind_at_the_next_start(mlflow_home, tmp_path, capsys):
    from pipeline import recovery, tracking
    from pipeline.fileio import atomic_dir

    data = tmp_path / "data"
    with atomic_dir(data / "policy") as prev:  # the previous good output, as the project writes one
        (prev / "policy.pt").write_bytes(b"the previous good policy")
    (data / "dynamics").mkdir()
    (data / "dynamics" / "model.pt").write_bytes(b"a dynamics model")
    (data / ".dynamics.0badc0de.partial").mkdir()  # another output's temp: not this stage's to clean
    (data / ".policy.notes").write_text("a user's file with a similar name")
    proc = _start_writer(data / "policy", tmp_path / "ready")
    try:
        live = list(data.glob(".policy.*.partial"))
        assert len(live) == 1 and (live[0] / "policy.pt").read_bytes() == b"half a policy"
        # a second start while the writer lives: its temp is in use, and so are its runs
        with recovery.claim(data / "policy") as done:
            assert done == []
        assert list(data.glob(".policy.*.partial")) == live
        assert tracking.fail_orphans(tracking.configure()) == []
        assert {n: s for n, (s, _) in _runs(mlflow_home).items()} == {"train_policy": "RUNNING",
                                                                       "train_policy.seed1": "RUNNING"}
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    before = _tree(data)
    # another host's run, whose process this host cannot see: left alone
    import mlflow

    exp = tracking.configure()
    far = mlflow.MlflowClient().create_run(exp, run_name="elsewhere",
                                           tags={"reinvbc.pid": str(proc.pid), "reinvbc.host": "another-host"})

    capsys.readouterr()
    with recovery.claim(data / "policy", tmp_path / "metrics" / "policy.json") as done:  # the next start
        assert done == [f"removed {live[0]} (left by an interrupted run)"]
        with tracking.stage_run("train_policy", {"policy": {"seeds": [1]}}):
            pass
    err = capsys.readouterr().err
    assert f"reinvbc: removed {live[0]} (left by an interrupted run)" in err
    assert f"process {proc.pid} on {socket.gethostname()} ended without closing the run (killed or crashed)" in err
    assert not live[0].exists()
    temp = str(live[0].relative_to(data))
    before = {k: v for k, v in before.items() if k != temp and not k.startswith(temp + "/")}
    assert _tree(data) == before  # the previous policy, the other output's temp, the user's file: all there

    runs = mlflow.search_runs(experiment_names=["reinvbc"], output_format="list")
    by_id = {r.info.run_id: r for r in runs}
    killed = [r for r in runs if r.data.tags.get("reinvbc.pid") == str(proc.pid) and r.info.run_id != far.info.run_id]
    assert sorted(r.info.run_name for r in killed) == ["train_policy", "train_policy.seed1"]
    for r in killed:
        assert r.info.status == "FAILED" and r.info.end_time is not None
        assert r.data.tags[tracking.FAILED_TAG].startswith(f"process {proc.pid} on {socket.gethostname()} ended "
                                                           "without closing the run (killed or crashed)")
    assert by_id[far.info.run_id].info.status == "RUNNING"
    assert sorted(r.info.status for r in runs) == ["FAILED", "FAILED", "FINISHED", "RUNNING"]


def test_a_reused_pid_does_not_keep_a_dead_run_running(mlflow_home):
    """The pid is alive (this process) but started at another time than the run's owner: the owner is gone."""
    import mlflow

    from pipeline import tracking

    exp = tracking.configure()
    client = mlflow.MlflowClient()
    tags = tracking.owner_tags()
    assert set(tags) == {"reinvbc.pid", "reinvbc.host", "reinvbc.pid_start"}  # Linux: /proc has the start time
    dead = client.create_run(exp, run_name="reused", tags=tags | {"reinvbc.pid_start": "1"})
    mine = client.create_run(exp, run_name="mine", tags=tags)
    untagged = client.create_run(exp, run_name="untagged")
    assert tracking.fail_orphans(exp) == [dead.info.run_id]
    assert [client.get_run(r.info.run_id).info.status for r in (dead, mine, untagged)] == ["FAILED", "RUNNING",
                                                                                            "RUNNING"]


def test_stale_temps_of_the_stage_outputs_go_and_nothing_else(tmp_path):
    from pipeline import recovery
    from pipeline.fileio import write_json

    data, metrics = tmp_path / "data", tmp_path / "metrics"
    (data / "dynamics").mkdir(parents=True)
    (data / "dynamics" / "model.pt").write_bytes(b"good")
    stale = [data / ".dynamics.1234abcd.partial", data / ".dynamics.5678ef90.old", data / ".partial-0a1b2c3d-dynamics"]
    for p in stale[:2]:
        p.mkdir()
        (p / "model.pt").write_bytes(b"stale")
    stale[2].write_text("a file-shaped temp of the same name")
    metrics.mkdir()
    stale.append(metrics / ".partial-deadbeef-dynamics.json")
    stale[-1].write_text('{"cut": ')
    write_json(metrics / "dynamics.json", {"ok": 1})
    keep = [data / ".dynamics.backup", data / ".dynamics.1234abcd.partial.txt", data / ".decoded.1234abcd.partial",
            data / ".partial-0a1b2c3d-dynamics2", metrics / ".partial-deadbeef-policy.json", data / "dynamics.old"]
    for p in keep:
        p.write_text("not a temp of this stage's outputs")
    gone = {str(s.relative_to(tmp_path)) for s in stale} | {str(s.relative_to(tmp_path) / "model.pt") for s in stale}
    before = {k: v for k, v in _tree(tmp_path).items() if k not in gone}
    with recovery.claim(data / "dynamics", metrics / "dynamics.json", None) as done:
        assert sorted(done) == sorted(f"removed {p} (left by an interrupted run)" for p in stale)
    assert _tree(tmp_path) == before
    with recovery.claim(data / "dynamics", metrics / "dynamics.json") as done:
        assert done == []  # nothing left to clean


def test_a_swap_cut_between_its_renames_gets_the_previous_output_back(tmp_path):
    """Killed after the old folder moved aside and before the new one moved in: the output is missing, its
    previous contents are in ``.NAME.*.old``; the next start puts them back (what dvc.lock still records)."""
    from pipeline import recovery

    old, new = tmp_path / ".decoded.0000aaaa.old", tmp_path / ".decoded.1111bbbb.partial"
    for p, text in ((old, "previous"), (new, "next")):
        p.mkdir()
        (p / "manifest.parquet").write_text(text)
    with recovery.claim(tmp_path / "decoded") as done:
        assert done == [f"restored {tmp_path / 'decoded'} from {old.name} (a folder swap cut by an interrupted run)",
                        f"removed {new} (left by an interrupted run)"]
    assert _tree(tmp_path) == {"decoded": None, "decoded/manifest.parquet": b"previous"}


def test_an_old_folder_alone_is_a_removal_cut_half_way_and_never_comes_back(tmp_path):
    """Killed while the replaced folder was being removed (the swap done, no ``.partial`` beside it), and the output
    deleted by the user since: the half-removed ``.old`` is cleaned, not put back as the output."""
    from pipeline import recovery

    old = tmp_path / ".decoded.0000aaaa.old"
    old.mkdir()
    (old / "half.parquet").write_text("what was left")
    with recovery.claim(tmp_path / "decoded") as done:
        assert done == [f"removed {old} (left by an interrupted run)"]
    assert _tree(tmp_path) == {}


def test_every_stage_output_persists_through_a_failed_run():
    """DVC deletes a stage's outputs before it runs unless they are ``persist: true`` (the failed-stage case runs
    in tests/e2e); every out and metric of every stage must be."""
    import yaml

    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    entries = {name: [o for key in ("outs", "metrics") for o in st.get(key, [])] for name, st in stages.items()}
    assert all(len(e) == 2 for e in entries.values())
    bad = {name: o for name, e in entries.items() for o in e
           if isinstance(o, str) or not next(iter(o.values())).get("persist")}
    assert bad == {}


def test_the_same_params_give_the_same_dynamics_files(dataset, episodes, mlflow_home, tmp_path):
    """``train_dynamics`` twice with the same params and seed: byte-identical outputs (no run id, host or time in
    them; DVC reruns nothing downstream). Each MLflow run is found from the files by the weights' hash."""
    import json

    import yaml

    from pipeline import tracking
    from pipeline.canbus.dbc import file_sha256
    from pipeline.stages import train_dynamics

    params = {"dynamics": {"hidden": 16, "fc": [16], "epochs": 2, "m": 3, "eval_every": 1, "baselines": False,
                           "plots": 1, "threads": 1, "device": "cpu"}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    for name in ("a", "b"):
        train_dynamics.run(tmp_path / "params.yaml", dataset, tmp_path / name, tmp_path / f"{name}.json")
    a, b = _tree(tmp_path / "a"), _tree(tmp_path / "b")
    assert a == b and len(a) >= 8
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert "mlflow_run_id" not in json.loads(a["config.json"])
    weights = file_sha256(tmp_path / "a" / "model.pt")
    (name, (_, tags)), = _runs(mlflow_home).items()  # the same stage and params: one name for both runs
    assert name.startswith("train_dynamics gru seed 0 [default ") and tags[tracking.WEIGHTS_TAG] == weights
    import mlflow

    both = mlflow.search_runs(experiment_names=["reinvbc"], output_format="list")
    assert [r.data.tags[tracking.WEIGHTS_TAG] for r in both] == [weights, weights]
    assert tracking.find_run("train_dynamics", tracking.WEIGHTS_TAG, weights) == both[0].info.run_id  # the newest
