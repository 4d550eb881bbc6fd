"""The vertical-acceleration convention: the contract's az is gravity-compensated (about 0 at rest); a raw IMU
(+9.81 m/s^2 at rest) is caught by decode and converted by the map's offset."""

import re

import numpy as np
import pytest
import yaml

from pipeline.canbus.axes import az_convention_note
from pipeline.canbus.decode import decode_log
from pipeline.canbus.encode import encode_run
from pipeline.canbus.logs import write_log
from pipeline.canbus.signalmap import load_signal_map
from pipeline.contract import OBS_CHANNELS
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode
from tests.conftest import SIGNALS

G = 9.80665


@pytest.fixture(scope="module")
def raw_imu_log(testcar, tmp_path_factory):
    """A stop whose AccelZ carries what a raw accelerometer reads: the simulator's az + g."""
    db, smap = testcar
    tr = run_episodes([make_episode("high_adhesion_straight", 40.0, seed=2, t_brake_s=0.5)], make_controller("abs"))
    frames = tr.frames[0].copy()
    assert abs(np.median(frames[:, OBS_CHANNELS.index("az")])) < 0.5  # the simulator's az: compensated
    frames[:, OBS_CHANNELS.index("az")] += G
    msgs = encode_run(db, smap, frames, tr.commands[0], int(tr.n_frames[0]), start_time=1.7e9)
    return write_log(tmp_path_factory.mktemp("imu") / "raw_imu.blf", msgs)


def _az_notes(rep: dict) -> list[str]:
    return [w for w in rep["warnings"] if w.startswith("az reads")]


def test_a_raw_imu_az_is_named_with_the_offset_to_add(testcar, raw_imu_log):
    db, smap = testcar
    res = decode_log(raw_imu_log, db, smap)
    note, = _az_notes(res.report.as_dict())
    assert "at rest" in note and "add offset: -9.80665" in note
    assert float(re.search(r"az reads ([+-][0-9.]+)", note).group(1)) == pytest.approx(G, abs=0.05)
    (a, df), = res.episodes
    assert np.median(df["az"][a.stop - a.start:]) == pytest.approx(G, abs=0.1)


def test_the_maps_offset_converts_a_raw_imu_to_the_contracts_az(testcar, raw_imu_log, tmp_path):
    db, _ = testcar
    doc = yaml.safe_load(SIGNALS.read_text())
    doc["dbc"] = str((SIGNALS.parent / doc["dbc"]).resolve())
    doc["channels"]["az"]["offset"] = -G
    (tmp_path / "imu.yaml").write_text(yaml.safe_dump(doc))
    res = decode_log(raw_imu_log, db, load_signal_map(tmp_path / "imu.yaml"))
    assert _az_notes(res.report.as_dict()) == []
    (a, df), = res.episodes
    assert abs(np.median(df["az"][a.stop - a.start:])) < 0.1  # at rest: about 0


def test_the_note_takes_the_rest_samples_and_says_invert_for_a_downward_axis():
    v = np.r_[np.full(50, 40.0), np.zeros(50)]
    assert az_convention_note({"v": v, "az": np.r_[np.full(50, 2.0), np.zeros(50)]}, 1.0) is None
    assert "invert: true" in az_convention_note({"v": v, "az": np.full(100, -G)}, 1.0)
    assert "no standstill" in az_convention_note({"v": np.full(100, 40.0), "az": np.full(100, G)}, 1.0)
    assert az_convention_note({"v": v}, 1.0) is None  # az not mapped
