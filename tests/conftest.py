"""Shared fixtures: paths, the shared fixture folder, a temporary MLflow store, simulated runs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
FIXTURES = SHARED / "fixtures"
DBC = ROOT / "data" / "dbc" / "reinvbc_testcar.dbc"
SIGNALS = ROOT / "data" / "dbc" / "signals.yaml"
PROJECT_FIXTURES = ROOT / "tests" / "fixtures"  #: the project's own fixtures (tests/fixtures/dbc/README.md)
TOYOTA_DBC = PROJECT_FIXTURES / "dbc" / "toyota_nodsu_pt_generated.dbc"  #: a production Toyota DBC (opendbc, MIT)
TOYOTA_SIGNALS = PROJECT_FIXTURES / "dbc" / "toyota_signals.yaml"  #: its signal map

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DO_NOT_TRACK", "1")
# a developer's team server (pipeline/backend.py) never receives the tests' runs: each test picks its store
os.environ.pop("MLFLOW_TRACKING_URI", None)


def copy_project(dst: Path) -> None:
    """Copy this checkout's files into ``dst`` as git sees them (tracked, and untracked but not ignored): no data,
    no store, no venv."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        if (ROOT / f).is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, dst / f)


def run_ok(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 600) -> str:
    """Run ``cmd`` in ``cwd``; its stdout and stderr, after asserting it succeeded (both shown when not)."""
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{cmd} failed:\n{res.stdout}\n{res.stderr}"
    return res.stdout + res.stderr


def tiny_project(dst: Path) -> dict[str, str]:
    """A git repository in ``dst`` holding a copy of this project's files on the tiny profile, committed; returns
    the environment to run its commands in (this venv's tools, the copy's code, the embedded store)."""
    copy_project(dst)
    bindir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bindir + os.pathsep + os.environ["PATH"], "PYTHONPATH": str(dst),
           "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    env.pop("REINVBC_HOME", None)
    run_ok(["git", "init", "-q"], dst, env)
    run_ok(["reinvbc", "params", "--profile", "tiny", "--write", "params.yaml"], dst, env)
    run_ok(["git", "add", "-A"], dst, env)
    run_ok(["git", "commit", "-qm", "tiny"], dst, env)
    return env


@pytest.fixture(autouse=True)
def _no_tracking_switch():
    """Every test starts without ``MLFLOW_TRACKING_URI``, and what a test put there goes with it:
    ``mlflow.set_tracking_uri`` (called by tests that read a store) exports the URI it is given, which would make
    that store the switch of every command a later test starts (``pipeline/backend.py``)."""
    os.environ.pop("MLFLOW_TRACKING_URI", None)
    yield
    os.environ.pop("MLFLOW_TRACKING_URI", None)


@pytest.fixture
def fixtures_dir() -> Path:
    """``../shared/fixtures`` (real logs and DBCs of other projects); skip when this checkout has none."""
    if not FIXTURES.is_dir():
        pytest.skip(f"shared fixtures not found at {FIXTURES}")
    return FIXTURES


@pytest.fixture
def mlflow_home(tmp_path, monkeypatch) -> Path:
    """A temporary project root for MLflow (sqlite store + artefacts)."""
    monkeypatch.setenv("REINVBC_HOME", str(tmp_path))
    return tmp_path


@pytest.fixture(scope="session")
def testcar():
    """The test car's DBC and signal map, loaded once."""
    from pipeline.canbus.dbc import load_dbc
    from pipeline.canbus.signalmap import load_signal_map

    smap = load_signal_map(SIGNALS)
    return load_dbc(smap.dbc_path), smap


@pytest.fixture(scope="session")
def toyota():
    """The production Toyota DBC and its signal map (``tests/fixtures/dbc``), loaded once."""
    from pipeline.canbus.dbc import load_dbc
    from pipeline.canbus.signalmap import load_signal_map

    smap = load_signal_map(TOYOTA_SIGNALS)
    return load_dbc(smap.dbc_path), smap


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """A small decoded dataset made with the simulator (4 runs), shared by the dynamics and policy tests."""
    from pipeline.canbus.build import build_dataset
    from pipeline.canbus.corpus import find_logs
    from pipeline.cli import main

    raw = tmp_path_factory.mktemp("dyn_raw")
    runs = [("high_adhesion_straight", "rule"), ("low_adhesion_straight", "random"),
            ("split_friction_straight", "rule"), ("high_adhesion_straight", "random")]
    for i, (sc, c) in enumerate(runs):
        assert main(["simulate", "--scenario", sc, "--speed", "40", "--seed", str(i), "--controller", c,
                     "--log", str(raw / f"{c}_{i}.blf")]) == 0
    out = tmp_path_factory.mktemp("dyn") / "decoded"
    build_dataset(find_logs([raw]), out, SIGNALS, workers=1, progress=False, root=raw)
    return out


@pytest.fixture(scope="session")
def episodes(dataset):
    """(train, val) episode sets of :func:`dataset` (3 train runs, 1 validation run)."""
    import pandas as pd

    from pipeline.dataset import MANIFEST
    from pipeline.dynamics.data import load_split

    # the CLI's run sheets say split "test"; assign the splits here
    man = pd.read_parquet(dataset / MANIFEST)
    man["split"] = ["train", "train", "train", "val"]
    man.to_parquet(dataset / MANIFEST)
    return load_split(dataset, "train"), load_split(dataset, "val")


@pytest.fixture(scope="session")
def norm(episodes):
    from pipeline.dynamics.data import Normaliser

    return Normaliser.fit(episodes[0]).state()

