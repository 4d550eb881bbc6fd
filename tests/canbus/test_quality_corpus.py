"""A corpus of bad logs, each with its exact expected outcome at the quality gate."""

import copy
import re

import can
import numpy as np
import pytest

from pipeline.canbus.decode import decode_log
from pipeline.canbus.encode import BusFaults, encode_run
from pipeline.canbus.logs import write_log
from pipeline.canbus.quality import ACCEPTED, QUARANTINED, WARNINGS
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode

WS_FRONT, WS_REAR = 0xA0, 0xA1


@pytest.fixture(scope="module")
def runs():
    specs = [make_episode("high_adhesion_straight", 30.0, seed=2, t_brake_s=0.5),
             make_episode("low_adhesion_straight", 30.0, seed=3, t_brake_s=0.5)]
    return run_episodes(specs, make_controller("abs"))


def _msgs(runs, testcar, i=0, start=1.7e9, faults=None):
    db, smap = testcar
    return encode_run(db, smap, runs.frames[i], runs.commands[i], int(runs.n_frames[i]),
                      {"master_pressure": runs.channel("pm")[i]}, start_time=start, faults=faults)


def _decode(tmp_path, testcar, msgs, name="run.blf"):
    db, smap = testcar
    path = write_log(tmp_path / name, msgs)
    return decode_log(path, db, smap)


def _status(res):
    return res.report.status, len(res.episodes)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_clean_log_is_accepted_with_one_episode(runs, testcar, tmp_path, suffix):
    res = _decode(tmp_path, testcar, _msgs(runs, testcar), "run" + suffix)
    assert _status(res) == (ACCEPTED, 1), res.report.as_dict()
    _, df = res.episodes[0]
    assert list(df)[:2] == ["t", "v"] and np.allclose(np.diff(df["t"]), 0.02)
    assert res.report.counts["unknown_id_frames"] == 0


@pytest.mark.parametrize("fraction", [0.15, 0.3, 0.5, 0.7, 0.85, 0.999])
def test_cut_blf_is_detected_and_keeps_only_complete_stops(runs, testcar, tmp_path, fraction):
    path = write_log(tmp_path / "run.blf", _msgs(runs, testcar))
    data = path.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: int(len(data) * fraction)])
    db, smap = testcar
    res = decode_log(cut, db, smap)
    rep = res.report.as_dict()
    assert rep["status"] == WARNINGS, rep
    assert any("read stopped early" in w and "truncated" in w for w in rep["warnings"]), rep
    assert len(res.episodes) <= 1
    if fraction <= 0.3:  # still in the pre-roll or mid-stop: no complete brake application
        assert not res.episodes


@pytest.mark.parametrize("n_bytes", [0, 40, 143])
def test_blf_cut_inside_its_header_is_quarantined(runs, testcar, tmp_path, n_bytes):
    path = write_log(tmp_path / "run.blf", _msgs(runs, testcar))
    cut = tmp_path / "cut.blf"
    cut.write_bytes(path.read_bytes()[:n_bytes])
    db, smap = testcar
    rep = decode_log(cut, db, smap).report.as_dict()
    assert rep["status"] == QUARANTINED and rep["reasons"], rep


@pytest.mark.parametrize("suffix,line_frac", [(".asc", 0.4), (".asc", 0.97), (".log", 0.4), (".log", 0.97)])
def test_text_logs_cut_mid_line(runs, testcar, tmp_path, suffix, line_frac):
    path = write_log(tmp_path / ("run" + suffix), _msgs(runs, testcar))
    lines = path.read_text().splitlines(keepends=True)
    k = int(len(lines) * line_frac)
    cut = tmp_path / ("cut" + suffix)
    cut.write_text("".join(lines[:k]) + lines[k][: len(lines[k]) // 2])
    db, smap = testcar
    res = decode_log(cut, db, smap)
    rep = res.report.as_dict()
    assert rep["status"] == WARNINGS, rep
    if suffix == ".asc":  # python-can raises on the half line, or the missing End TriggerBlock gives it away
        assert any("stopped early" in w for w in rep["warnings"]), rep
    else:  # candump has no end marker; the half line is a frame with a short payload
        assert any("length mismatch" in w for w in rep["warnings"]) or any("stopped early" in w
                                                                           for w in rep["warnings"])
    assert len(res.episodes) == (1 if line_frac > 0.9 else 0)


def test_flipped_payload_byte_fails_its_checksum(runs, testcar, tmp_path):
    msgs = _msgs(runs, testcar)
    target = next(i for i, m in enumerate(msgs) if m.arbitration_id == WS_FRONT and i > 500)
    msgs[target] = copy.deepcopy(msgs[target])
    msgs[target].data[1] ^= 0x10
    res = _decode(tmp_path, testcar, msgs)
    rep = res.report.as_dict()
    assert rep["status"] == WARNINGS and len(res.episodes) == 1
    assert any(w.startswith("checksum errors in WHEEL_SPEED_FRONT: 1/") and f"frame {target}" in w
               for w in rep["warnings"]), rep


@pytest.mark.parametrize("rate,status", [(0.005, WARNINGS), (0.1, QUARANTINED)])
def test_bad_checksums_warn_or_quarantine_by_rate(runs, testcar, tmp_path, rate, status):
    res = _decode(tmp_path, testcar, _msgs(runs, testcar, faults=BusFaults(bad_checksum=rate, seed=3)))
    rep = res.report.as_dict()
    assert rep["status"] == status, rep
    if status == QUARANTINED:
        assert any("checksum errors" in r and "exceeds 2.0%" in r for r in rep["reasons"])
        assert not res.episodes


@pytest.mark.parametrize("n_bad,status", [(1, WARNINGS), (60, QUARANTINED)])
def test_wrong_dlc(runs, testcar, tmp_path, n_bad, status):
    msgs = _msgs(runs, testcar)
    idx = [i for i, m in enumerate(msgs) if m.arbitration_id == WS_REAR][10: 10 + n_bad]
    for i in idx:
        m = msgs[i]
        msgs[i] = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False,
                              data=m.data[:6], channel=0)
    rep = _decode(tmp_path, testcar, msgs).report.as_dict()
    assert rep["status"] == status, rep
    assert any("length mismatch in WHEEL_SPEED_REAR" in x for x in rep["reasons"] + rep["warnings"])


def test_time_going_backwards_is_quarantined_with_its_position(runs, testcar, tmp_path):
    msgs = _msgs(runs, testcar)
    msgs[700] = copy.deepcopy(msgs[700])
    msgs[700].timestamp -= 0.5
    rep = _decode(tmp_path, testcar, msgs, "run.log").report.as_dict()
    assert rep["status"] == QUARANTINED
    assert len(rep["reasons"]) == 1
    assert re.fullmatch(r"time goes backwards by 0\.(49|50)\d s at frame 700", rep["reasons"][0]), rep["reasons"]


def test_missing_wheel_speed_message_is_quarantined(runs, testcar, tmp_path):
    msgs = [m for m in _msgs(runs, testcar) if m.arbitration_id != WS_REAR]
    rep = _decode(tmp_path, testcar, msgs).report.as_dict()
    assert rep["status"] == QUARANTINED
    assert "required channel w_rl missing (no valid WHEEL_SPEED_REAR.WhlSpd_RL)" in rep["reasons"]
    assert "required channel w_rr missing (no valid WHEEL_SPEED_REAR.WhlSpd_RR)" in rep["reasons"]


def test_dropped_frames_show_as_counter_errors(runs, testcar, tmp_path):
    few = _decode(tmp_path, testcar, _msgs(runs, testcar, faults=BusFaults(drop=0.01, seed=5))).report.as_dict()
    many = _decode(tmp_path, testcar, _msgs(runs, testcar, faults=BusFaults(drop=0.2, seed=5))).report.as_dict()
    assert few["status"] == WARNINGS and any("counter errors" in w for w in few["warnings"])
    assert many["status"] == QUARANTINED and any("counter errors" in r for r in many["reasons"])


def test_a_long_gap_in_a_stop_drops_that_episode_with_its_reason(runs, testcar, tmp_path):
    msgs = _msgs(runs, testcar)
    t0 = msgs[0].timestamp
    msgs = [m for m in msgs if not (m.arbitration_id == WS_FRONT and 0.8 < m.timestamp - t0 < 0.9)]
    res = _decode(tmp_path, testcar, msgs)
    rep = res.report.as_dict()
    assert rep["status"] == WARNINGS and not res.episodes
    assert any("gaps > 3 periods in WHEEL_SPEED_FRONT: 1/" in w for w in rep["warnings"])
    assert any("gap in w_fl, w_fr" in w for w in rep["warnings"])


def test_unknown_ids_are_counted_not_fatal(runs, testcar, tmp_path):
    msgs = _msgs(runs, testcar)
    extra = [can.Message(timestamp=m.timestamp + 1e-4, arbitration_id=0x7FF, is_extended_id=False, data=b"\x01\x02",
                         channel=0)
             for m in msgs[::10]]
    res = _decode(tmp_path, testcar, sorted(msgs + extra, key=lambda m: m.timestamp))
    assert _status(res) == (ACCEPTED, 1)
    assert res.report.counts["unknown_id_frames"] == len(extra)


@pytest.mark.parametrize("n_bad,status", [(1, WARNINGS), (40, QUARANTINED)])
def test_implausible_values(runs, testcar, tmp_path, n_bad, status):
    db, _ = testcar
    msgs = _msgs(runs, testcar)
    idx = [i for i, m in enumerate(msgs) if m.arbitration_id == 0x140][5: 5 + n_bad]  # BRAKE_PRESSURE
    msg = db.get_message_by_frame_id(0x140)
    from pipeline.canbus.e2e import Protection

    prot = Protection(msg, testcar[1].integrity["BRAKE_PRESSURE"])

    for i in idx:
        vals = db.decode_message(0x140, msgs[i].data, decode_choices=False)
        vals["WhlPress_FL"] = 40.0  # 40 MPa: beyond any brake system
        data = prot.protect(bytearray(msg.encode(vals)))
        msgs[i] = can.Message(timestamp=msgs[i].timestamp, arbitration_id=0x140, is_extended_id=False, data=data,
                              channel=0)
    rep = _decode(tmp_path, testcar, msgs).report.as_dict()
    assert rep["status"] == status, rep
    assert any("implausible values in p_fl" in x for x in rep["reasons"] + rep["warnings"])


def test_two_stops_in_one_log_and_a_stop_without_standstill(runs, testcar, tmp_path):
    first = _msgs(runs, testcar, 0, start=1.7e9)
    second = _msgs(runs, testcar, 1, start=1.7e9 + 20.0)
    cut = [m for m in _msgs(runs, testcar, 0, start=1.7e9 + 40.0) if m.timestamp < 1.7e9 + 40.0 + 0.8]
    res = _decode(tmp_path, testcar, first + second + cut)
    rep = res.report.as_dict()
    assert len(res.episodes) == 2 and res.partial_applications == 1
    assert rep["status"] == WARNINGS  # counters restart at each joined run; one stop never reached standstill
    assert any("did not reach standstill" in w for w in rep["warnings"])
    v0s = [float(df["v"][a.onset - a.start]) for a, df in res.episodes]
    assert v0s == pytest.approx([30.0, 30.0], abs=1.0)


@pytest.mark.parametrize("name,content", [("junk.blf", b"\x00" * 500), ("junk.asc", b"hello world\n" * 50),
                                          ("junk.log", b"\x89PNG garbage\n"), ("empty.blf", b"")])
def test_garbage_files_are_quarantined(testcar, tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    db, smap = testcar
    rep = decode_log(path, db, smap).report.as_dict()
    assert rep["status"] == QUARANTINED and rep["reasons"], rep


def test_every_shared_real_log_goes_through_the_gate(fixtures_dir, testcar):
    db, smap = testcar
    for path in sorted((fixtures_dir / "logs").iterdir()):
        if path.suffix == ".txt":
            continue
        rep = decode_log(path, db, smap).report.as_dict()  # never raises
        assert rep["status"] == QUARANTINED  # none of them carries our car's channels
        assert rep["reasons"]
