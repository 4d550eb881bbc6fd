"""Shared fixtures: paths, the shared fixture folder, a temporary MLflow store, simulated runs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
FIXTURES = SHARED / "fixtures"
DBC = ROOT / "data" / "dbc" / "reinvbc_testcar.dbc"
SIGNALS = ROOT / "data" / "dbc" / "signals.yaml"

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DO_NOT_TRACK", "1")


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
