import json

import numpy as np
import pandas as pd
import pytest

from pipeline.canbus.build import build_dataset
from pipeline.canbus.corpus import find_logs
from pipeline.cli import main
from pipeline.contract import MANIFEST_COLUMNS, OBS_CHANNELS
from pipeline.dataset import dataset_digest, read_episode, read_manifest
from tests.conftest import SIGNALS


@pytest.fixture(scope="module")
def decoded(tmp_path_factory):
    raw = tmp_path_factory.mktemp("raw")
    for i, sc in enumerate(["high_adhesion_straight", "split_friction_straight"]):
        assert main(["simulate", "--scenario", sc, "--speed", "40", "--seed", str(i), "--controller", "rule",
                     "--log", str(raw / f"run{i}.blf")]) == 0
    out = tmp_path_factory.mktemp("dec") / "decoded"
    res = build_dataset(find_logs([raw]), out, SIGNALS, workers=1, progress=False, root=raw)
    return out, res


def test_episode_files_carry_units_and_provenance(decoded):
    out, res = decoded
    man = read_manifest(out)
    assert list(man.columns[: len(MANIFEST_COLUMNS)]) == list(MANIFEST_COLUMNS)
    df, meta = read_episode(out / man["path"][0])
    assert list(df.columns) == ["t", *OBS_CHANNELS, "u_fl", "u_fr", "u_rl", "u_rr"]
    assert df["t"].dtype == np.float64 and df["v"].dtype == np.float32 and df["u_fl"].dtype == np.int8
    assert meta["units"]["p_fl"] == "MPa" and meta["units"]["t"] == "s"
    ep = meta["episode"]
    assert ep["source_sha256"] == man["source_sha256"][0] and len(ep["dbc_sha256"]) == 64
    assert ep["scenario"] in ("high_adhesion_straight", "split_friction_straight")  # from the run sheet
    assert abs(df["t"].iloc[round(ep["onset_s"] / 0.02)] - 0.5) < 1e-9  # pre-roll of 0.5 s before onset


def test_digest_follows_the_bytes(decoded):
    out, res = decoded
    man = read_manifest(out)
    assert dataset_digest(man) == res.digest
    changed = man.copy()
    changed.loc[0, "file_sha256"] = "0" * 64
    assert dataset_digest(changed) != res.digest


def test_quality_report_files(decoded):
    out, _ = decoded
    q = json.loads((out / "quality.json").read_text())
    assert q["summary"]["logs"] == 2 and q["summary"]["episodes"] == 2
    assert "| run0.blf | accepted |" in (out / "quality.md").read_text()
    with pytest.raises(FileNotFoundError, match="run `reinvbc decode` first"):
        read_manifest(out / "nowhere")
    assert isinstance(read_manifest(out), pd.DataFrame)
