"""A moved or copied checkout's MLflow store reads and writes its own ``mlruns/`` (pipeline/store.py), with a real
store: a run with an artefact, a logged pyfunc model registered as a version with an alias."""

from __future__ import annotations

import hashlib
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import mlflow
import mlflow.pyfunc
import pytest

from pipeline import tracking
from pipeline.store import StoreMovedError, relocate
from tests.conftest import ROOT

MODEL = "reinvbc-policy"


class Doubler(mlflow.pyfunc.PythonModel):
    """A model small enough to log in a second: twice its input."""

    _skip_type_hint_validation = True  # MLflow's switch for its "add type hints" warning

    def predict(self, context, model_input, params=None):
        return [2 * x for x in model_input]


@pytest.fixture(scope="module")
def original(tmp_path_factory) -> Path:
    """A checkout folder holding a store: one run with ``note.txt``, a registered model version aliased champion."""
    root = tmp_path_factory.mktemp("store") / "original"
    root.mkdir()
    cwd = os.getcwd()
    os.chdir(root)  # MLflow puts the Default experiment under the working folder: make it this checkout's too
    try:
        exp = tracking.configure(root)
        with mlflow.start_run(experiment_id=exp, run_name="train_policy") as run:
            (root / "note.txt").write_text("original")
            mlflow.log_artifact(str(root / "note.txt"))
            mlflow.pyfunc.log_model(name="policy", python_model=Doubler(), registered_model_name=MODEL,
                                    pip_requirements=[])
        mlflow.MlflowClient().set_registered_model_alias(MODEL, "champion", "1")
    finally:
        os.chdir(cwd)
    (root / "run_id").write_text(run.info.run_id)
    return root


def _texts(db: Path) -> list[str]:
    """Every text value in the sqlite file ``db``."""
    con = sqlite3.connect(db)
    out = []
    for (table,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'"):
        for row in con.execute(f'SELECT * FROM "{table}"'):
            out += [v for v in row if isinstance(v, str)]
    con.close()
    return out


def _tree(root: Path) -> dict[str, str]:
    """Every file under ``root`` with its SHA-256."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _check_in_new_process(root: Path, old: Path) -> None:
    """:func:`check_uses` in a new Python process, as the moved checkout's next stage would run (MLflow caches a
    run's artefact store in the process that used it)."""
    code = f"from pathlib import Path; from tests.test_store import check_uses; check_uses(Path({str(root)!r}), " \
           f"Path({str(old)!r}))"
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr[-3000:]


def check_uses(root: Path, old: Path) -> None:
    """The store at ``root`` reads and writes ``root/mlruns`` only and serves its registered model."""
    assert not [v for v in _texts(root / "mlflow.db") if str(old) in v]
    exp = tracking.configure(root)
    assert mlflow.get_experiment(exp).artifact_location == (root / "mlruns").as_uri()
    run_id = (root / "run_id").read_text()
    (root / "mlruns" / run_id / "artifacts" / "note.txt").write_text("this checkout's own copy")
    got = Path(mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path="note.txt", dst_path=str(root / "dl")))
    assert got.read_text() == "this checkout's own copy"
    with mlflow.start_run(run_id=run_id):
        mlflow.log_text("written after the move", "after.txt")
    with mlflow.start_run(experiment_id=exp, run_name="later") as later:
        mlflow.log_text("a new run", "new.txt")
    for rid, name in ((run_id, "after.txt"), (later.info.run_id, "new.txt")):
        assert (root / "mlruns" / rid / "artifacts" / name).is_file()
    model = mlflow.pyfunc.load_model(f"models:/{MODEL}@champion")
    assert model.predict([1, 2]) == [2, 4]
    where = mlflow.MlflowClient().get_model_version_download_uri(MODEL, "1")
    assert where.startswith((root / "mlruns").as_uri() + "/")


def test_a_moved_store_reads_and_writes_its_new_place(original, tmp_path, capsys):
    first = tmp_path / "first"
    shutil.copytree(original, first)
    relocate(first, quiet=True)
    moved = tmp_path / "moved checkout"  # a space: the URI form is percent-encoded
    first.rename(moved)
    tracking.configure(moved)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"from {first}/mlruns to {moved}/mlruns" in lines[0]
    _check_in_new_process(moved, first)
    assert not first.exists()
    assert relocate(moved) == 0  # done once


def test_a_copied_store_leaves_the_original_checkout_alone(original, tmp_path):
    before = _tree(original)
    copy = tmp_path / "copy"
    shutil.copytree(original, copy)
    assert relocate(copy, quiet=True) >= 5  # experiments (2), run, logged model, model version
    _check_in_new_process(copy, original)
    assert _tree(original) == before
    assert relocate(original) == 0


def test_a_store_copied_without_its_artefacts_is_refused_untouched(original, tmp_path):
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy2(original / "mlflow.db", bare / "mlflow.db")
    db = (bare / "mlflow.db").read_bytes()
    with pytest.raises(StoreMovedError, match=r"cp -a .*original/mlruns/\. .*bare/mlruns/"):
        tracking.configure(bare)
    assert (bare / "mlflow.db").read_bytes() == db


def test_no_store_and_an_unmoved_store_are_left_as_they_are(original, tmp_path):
    assert relocate(tmp_path) == 0 and not (tmp_path / "mlflow.db").exists()
    db = (original / "mlflow.db").read_bytes()
    assert relocate(original) == 0
    assert (original / "mlflow.db").read_bytes() == db
