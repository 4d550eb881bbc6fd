"""The one switch to a team's store (``MLFLOW_TRACKING_URI``, pipeline/backend.py): what it accepts, what it
refuses in one line, and that the embedded store stays the default and an explicit folder stays embedded."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pipeline import backend, tracking


@pytest.mark.parametrize(("value", "expected"), [
    (None, None), ("", None), ("  ", None),
    ("http://127.0.0.1:5050/", "http://127.0.0.1:5050"),
    ("https://mlflow.team.example", "https://mlflow.team.example"),
    ("postgresql://reinvbc@db:5432/mlflow", "postgresql://reinvbc@db:5432/mlflow"),
])
def test_the_switch_names_a_server_a_database_or_nothing(value, expected):
    env = {} if value is None else {backend.ENV: value}
    assert backend.shared_uri(env) == expected


@pytest.mark.parametrize(("value", "says"), [
    ("htp:/127.0.0.1:5000", "not a tracking server"),
    ("127.0.0.1:5000", "not a tracking server"),
    ("sqlite:///mlflow.db", "unset it for the project's own mlflow.db"),
    ("file:///tmp/mlruns", "unset it for the project's own mlflow.db"),
    ("http://", "not a tracking server"),
])
def test_anything_else_is_refused_naming_the_value(value, says):
    with pytest.raises(backend.TrackingUriError, match=says) as err:
        backend.shared_uri({backend.ENV: value})
    assert repr(value) in str(err.value) and "\n" not in str(err.value)


def test_configure_exports_nothing_so_a_command_it_starts_finds_its_own_store(mlflow_home, monkeypatch):
    import os

    tracking.configure()  # mlflow.set_tracking_uri alone would export the URI it is given
    assert backend.ENV not in os.environ and tracking.configure()  # a second stage in the same process
    monkeypatch.setenv(backend.ENV, "http://127.0.0.1:9")
    tracking.configure(mlflow_home)  # an explicit folder: its own store, and the user's switch stays as it was
    assert os.environ[backend.ENV] == "http://127.0.0.1:9"
    assert backend.shared_uri({backend.ENV: backend.embedded_uri(mlflow_home)}, root=mlflow_home) is None
    with pytest.raises(backend.TrackingUriError):  # another folder's store is not ours
        backend.shared_uri({backend.ENV: backend.embedded_uri(mlflow_home / "elsewhere")}, root=mlflow_home)


def test_a_password_never_reaches_a_message():
    uri = "postgresql://reinvbc:s3cret@db:5432/mlflow"
    assert backend.redact(uri) == "postgresql://reinvbc:***@db:5432/mlflow"
    assert backend.redact("http://127.0.0.1:5050") == "http://127.0.0.1:5050"
    assert backend.is_server("http://a:1") and not backend.is_server(uri) and not backend.is_server(None)


def test_unset_is_the_embedded_store_and_an_explicit_folder_stays_embedded(mlflow_home, monkeypatch, tmp_path):
    tracking.configure()
    assert (mlflow_home / "mlflow.db").is_file() and tracking.store_label() == str(mlflow_home / "mlflow.db")
    monkeypatch.setenv(backend.ENV, "http://127.0.0.1:9")  # nothing listens there: never asked below
    assert tracking.store_label() == "the MLflow store at http://127.0.0.1:9" and not tracking.store_missing()
    other = tmp_path / "other"
    other.mkdir()
    tracking.configure(other)  # reinvbc ui --root, the screenshots: that folder's own store
    assert (other / "mlflow.db").is_file()


def test_a_bad_switch_stops_a_command_in_one_line_and_writes_nothing(tmp_path):
    env = {"PATH": str(tmp_path), "REINVBC_HOME": str(tmp_path), backend.ENV: "sqlite:///elsewhere.db",
           "MLFLOW_DISABLE_TELEMETRY": "true", "DO_NOT_TRACK": "1", "HOME": str(tmp_path)}
    res = subprocess.run([sys.executable, "-m", "pipeline.cli", "pull", "--out", str(tmp_path / "b")], env=env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "MLFLOW_TRACKING_URI='sqlite:///elsewhere.db'" in res.stderr
    assert not (tmp_path / "mlflow.db").exists() and not (tmp_path / "elsewhere.db").exists()
