"""A DVC remote for a team (a shared folder): the pipeline's outputs pushed from one checkout and pulled into a
teammate's fresh clone, byte for byte, with nothing left to re-run. Git carries dvc.lock (and params.yaml), the
remote every file dvc.lock names: the raw campaign, the dataset, the models, the evaluation and the metrics."""

from __future__ import annotations

import shutil

import pytest
import yaml

from tests.conftest import run_ok

pytestmark = pytest.mark.slow


def _outputs(root) -> dict[str, bytes]:
    """Every file of every output that ``root/dvc.lock`` names, with its bytes."""
    lock = yaml.safe_load((root / "dvc.lock").read_text())
    paths = [o["path"] for st in lock["stages"].values() for o in st.get("outs", [])]
    files = {}
    for rel in paths:
        p = root / rel
        for f in [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file()):
            files[str(f.relative_to(root))] = f.read_bytes()
    return files


def test_a_teammate_pulls_every_output_from_the_remote_and_nothing_is_left_to_run(team_project, tmp_path):
    dst, env, _, _ = team_project
    origin = tmp_path / "origin"
    shutil.copytree(dst, origin, symlinks=True)
    env = {**env, "PYTHONPATH": str(origin)}
    remote = tmp_path / "remote"
    run_ok(["dvc", "remote", "add", "-d", "team", str(remote)], origin, env)
    run_ok(["git", "add", "dvc.lock", ".dvc/config"], origin, env)
    run_ok(["git", "commit", "-qm", "outputs of dvc repro"], origin, env)
    run_ok(["dvc", "push"], origin, env)
    assert any(remote.rglob("*"))

    mate = tmp_path / "mate"
    run_ok(["git", "clone", "-q", str(origin), str(mate)], tmp_path, env)
    env = {**env, "PYTHONPATH": str(mate)}
    assert not (mate / "data" / "policy").exists()
    run_ok(["dvc", "pull"], mate, env)
    theirs, ours = _outputs(mate), _outputs(origin)
    assert any(k.startswith("data/raw/") for k in ours) and any(k.startswith("metrics/") for k in ours)
    assert theirs.keys() == ours.keys() and all(theirs[k] == ours[k] for k in ours)
    status = run_ok(["dvc", "status"], mate, env)
    assert "Data and pipelines are up to date" in status, status
