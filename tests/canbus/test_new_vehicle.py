"""A different car needs only a DBC and a signal map: the real VW MQB DBC mapped onto the canonical channels."""

import copy
import re

import numpy as np
import pytest
import yaml

from pipeline.canbus.dbc import load_dbc
from pipeline.canbus.decode import decode_log
from pipeline.canbus.encode import encode_run
from pipeline.canbus.logs import read_log, write_log
from pipeline.canbus.signalmap import load_signal_map
from pipeline.canbus.vdecode import MessageDecoder
from pipeline.contract import OBS_CHANNELS
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode
from tests.canbus.mqb_vectors import MQB_DATA_IDS

VW_MAP = {
    "vehicle": "vw_mqb",
    "channels": {
        "v": {"message": "ESP_21", "signal": "ESP_v_Signal", "unit": "km/h"},
        "w_fl": {"message": "ESP_19", "signal": "ESP_VL_Radgeschw_02", "unit": "km/h"},
        "w_fr": {"message": "ESP_19", "signal": "ESP_VR_Radgeschw_02", "unit": "km/h"},
        "w_rl": {"message": "ESP_19", "signal": "ESP_HL_Radgeschw_02", "unit": "km/h"},
        "w_rr": {"message": "ESP_19", "signal": "ESP_HR_Radgeschw_02", "unit": "km/h"},
        "ax": {"message": "ESP_02", "signal": "ESP_Laengsbeschl", "unit": "m/s^2"},
        "ay": {"message": "ESP_02", "signal": "ESP_Querbeschleunigung", "unit": "g"},
        "yaw_rate": {"message": "ESP_02", "signal": "ESP_Gierrate", "unit": "deg/s",
                     "sign": {"signal": "ESP_VZ_Gierrate", "negative_when": 1}},
        "p_fl": {"message": "ESP_05", "signal": "ESP_Bremsdruck", "unit": "bar"},
        "steer": {"message": "LWI_01", "signal": "LWI_Lenkradwinkel", "unit": "deg",
                  "sign": {"signal": "LWI_VZ_Lenkradwinkel", "negative_when": 1}},
        # the MQB bus carries no pedal force: a proxy from the driver-braking bit (0 or 500 N)
        "f_brake": {"message": "ESP_05", "signal": "ESP_Fahrer_bremst", "unit": "as_is", "factor": 500.0},
    },
    # the MQB's real end-to-end protection (AUTOSAR E2E profile 2; data IDs as on the car: tests/canbus/mqb_vectors.py)
    "integrity": {name: {"counter": "COUNTER", "checksum": "CHECKSUM", "algorithm": "crc8_autosar",
                         "data_id": MQB_DATA_IDS[name]} for name in ("ESP_21", "ESP_05", "LWI_01")},
}
# Resolution of each mapped signal in channel units (DBC factor x unit conversion).
RES = {"v": 0.01, "w_fl": 0.0075, "ax": 0.03125, "ay": 0.01 * 9.80665, "yaw_rate": 0.01 * np.pi / 180,
       "p_fl": 0.03, "steer": 0.1 * np.pi / 180, "f_brake": 1000.0}


@pytest.fixture(scope="module")
def vw(fixtures_dir_module):
    return load_dbc(fixtures_dir_module / "dbc" / "vw_mqb.dbc")


@pytest.fixture(scope="module")
def fixtures_dir_module():
    from tests.conftest import FIXTURES

    if not FIXTURES.is_dir():
        pytest.skip("shared fixtures absent")
    return FIXTURES


@pytest.fixture(scope="module")
def vw_map(tmp_path_factory, fixtures_dir_module):
    path = tmp_path_factory.mktemp("vw") / "vw_signals.yaml"
    path.write_text(yaml.safe_dump({"dbc": str(fixtures_dir_module / "dbc" / "vw_mqb.dbc"), **VW_MAP}))
    return load_signal_map(path)


@pytest.fixture(scope="module")
def curve_run():
    # a curve (yaw rate and steering with a sign), braking with abs: every mapped channel moves
    return run_episodes([make_episode("split_friction_curve", 35.0, seed=9, t_brake_s=0.5)], make_controller("abs"))


def test_vw_map_validates_against_the_production_dbc(vw, vw_map):
    vw_map.validate(vw)
    assert vw_map.channels["yaw_rate"].sign_signal == "ESP_VZ_Gierrate"


def test_vw_frames_decode_back_to_the_simulated_values(vw, vw_map, curve_run, tmp_path):
    tr = curve_run
    msgs = encode_run(vw, vw_map, tr.frames[0], tr.commands[0], int(tr.n_frames[0]), start_time=1.6e9)
    path = write_log(tmp_path / "vw.blf", msgs)
    back = list(read_log(path))
    assert len(back) == len(msgs)
    by_id = {}
    for m in back:
        by_id.setdefault(m.arbitration_id, []).append(m)
    checked = set()
    for fid, ms in by_id.items():
        msg = vw.get_message_by_frame_id(fid)
        data = np.array([list(m.data) for m in ms], dtype=np.uint8)
        dec = MessageDecoder(msg).decode(data)
        t = np.array([m.timestamp for m in ms]) - 1.6e9
        k = np.minimum((t / 0.01 + 1e-6).astype(int), int(tr.n_frames[0]) - 1)
        for src in vw_map.channels.values():
            if src.message != msg.name:
                continue
            got = src.to_channel(dec[src.signal], dec[src.sign_signal] if src.sign_signal else None)
            want = tr.frames[0, k, OBS_CHANNELS.index(src.channel)]
            sig = msg.get_signal_by_name(src.signal)
            lo, hi = (sig.minimum * src.scale + src.offset, sig.maximum * src.scale + src.offset)
            want = np.clip(want, min(lo, -hi) if src.sign_signal else lo, hi)
            tol = RES.get(src.channel, RES["w_fl"]) / 2 + 1e-9
            assert np.abs(got - want).max() <= tol, src.channel
            checked.add(src.channel)
    assert checked == set(VW_MAP["channels"])
    assert np.ptp(tr.frames[0, :, OBS_CHANNELS.index("yaw_rate")]) > 0.2  # the sign bit was exercised


def test_vw_log_decodes_into_an_episode_of_the_mapped_channels(vw, vw_map, curve_run, tmp_path):
    tr = curve_run
    msgs = encode_run(vw, vw_map, tr.frames[0], tr.commands[0], int(tr.n_frames[0]), start_time=1.6e9)
    path = write_log(tmp_path / "vw.log", msgs)
    res = decode_log(path, vw, vw_map)
    assert res.report.status == "accepted", res.report.as_dict()
    (a, df), = res.episodes
    assert set(df) == {"t", *VW_MAP["channels"]}
    truth = tr.metrics(0)
    assert float(df["v"][a.onset - a.start]) == pytest.approx(truth.v0_kmh, abs=1.0)
    assert df["yaw_rate"][: a.onset - a.start].mean() == pytest.approx(35 / 3.6 / 40, rel=0.1)
    assert df["steer"][0] > 0.3  # left curve: positive steering-wheel angle through the sign bit


def test_vw_frames_carry_the_real_mqb_checksums_which_the_j1850_scheme_rejects(vw, vw_map, curve_run, tmp_path):
    tr = curve_run
    msgs = encode_run(vw, vw_map, tr.frames[0], tr.commands[0], int(tr.n_frames[0]), start_time=1.6e9)
    path = write_log(tmp_path / "vw.blf", msgs)
    rep = decode_log(path, vw, vw_map).report.as_dict()
    assert not any("checksum" in x or "counter" in x for x in rep["warnings"] + rep["reasons"]), rep
    doc = copy.deepcopy({**VW_MAP, "dbc": str(vw_map.dbc_path)})
    for entry in doc["integrity"].values():  # the project's old, only scheme
        entry["algorithm"] = "crc8_j1850"
        del entry["data_id"]
    (tmp_path / "j1850.yaml").write_text(yaml.safe_dump(doc))
    rep = decode_log(path, vw, load_signal_map(tmp_path / "j1850.yaml")).report.as_dict()
    assert rep["status"] == "quarantined"
    for name, fid in (("ESP_21", 0xFD), ("ESP_05", 0x106), ("LWI_01", 0x86)):  # all but chance 1/256 matches
        n = sum(m.arbitration_id == fid for m in msgs)
        bad, = (int(re.search(r": (\d+)/", x).group(1)) for x in rep["reasons"] if f"checksum errors in {name}:" in x)
        assert bad > 0.95 * n, (name, bad, n)
