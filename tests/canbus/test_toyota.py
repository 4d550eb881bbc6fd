"""A second production car: the Toyota DBC (opendbc, tests/fixtures/dbc) through its signal map — big-endian
signals, no cycle times, a byte-sum checksum, a steering angle combined from two signals, a brake switch as
f_brake, and no pressures, pedal forces or az."""

import can
import numpy as np
import pytest

from pipeline.canbus.dbc import physical_range
from pipeline.canbus.decode import decode_log
from pipeline.canbus.e2e import Protection
from pipeline.canbus.encode import COMMAND_PERIOD, SAMPLE_PERIOD, MessagePlan, message_plans
from pipeline.canbus.logs import write_log
from pipeline.contract import OBS_CHANNELS
from pipeline.deploy.frames import LiveDecoder
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode

CHANNELS = {"v", "w_fl", "w_fr", "w_rl", "w_rr", "ax", "ay", "yaw_rate", "steer", "f_brake"}


@pytest.fixture(scope="module")
def curve_run():
    # a left curve braked with abs: yaw rate and steering move, with their signs
    return run_episodes([make_episode("split_friction_curve", 35.0, seed=9, t_brake_s=0.5)], make_controller("abs"))


def _drive(db, smap, tr, seed: int = 0) -> list[can.Message]:
    """The run as the car sends it: each message every 24-32 ms (uniform jitter, as on the real drive), frames
    encoded and protected through the map (python-can messages, time-ordered)."""
    rng = np.random.default_rng(seed)
    n_frames = int(tr.n_frames[0])
    out = []
    for plan in message_plans(db, smap):
        times = np.cumsum(rng.uniform(0.024, 0.032, int(n_frames * SAMPLE_PERIOD / 0.024) + 1))
        for n, t in enumerate(times[times < n_frames * SAMPLE_PERIOD]):
            k = min(int(t / SAMPLE_PERIOD), n_frames - 1)
            data = plan.encode(n, tr.frames[0, k], tr.commands[0, min(int(t / COMMAND_PERIOD), n_frames // 2 - 1)])
            out.append(can.Message(timestamp=1.6e9 + t, arbitration_id=plan.msg.frame_id, is_extended_id=False,
                                   data=bytes(data), channel=0))
    return sorted(out, key=lambda m: m.timestamp)


def test_toyota_map_fits_the_production_dbc(toyota):
    db, smap = toyota
    smap.validate(db)
    assert set(smap.channels) == CHANNELS
    assert all(m.cycle_time is None for m in db.messages)  # the periods must come from the log
    assert smap.integrity["SPEED"].algorithm == "toyota_sum8"
    # KINEMATICS writes raw counts as its range ([0|65535] on 10-bit fields): the encoder saturates to what the
    # field holds instead, so negative yaw rates and decelerations survive
    yaw = db.get_message_by_name("KINEMATICS").get_signal_by_name("YAW_RATE")
    assert physical_range(yaw) == pytest.approx((-125.0, -125.0 + 1023 * 0.244))
    assert physical_range(db.get_message_by_name("SPEED").get_signal_by_name("SPEED")) == (0, 250)


def test_a_toyota_drive_decodes_into_an_episode_of_the_mapped_channels(toyota, curve_run, tmp_path):
    db, smap = toyota
    tr = curve_run
    msgs = _drive(db, smap, tr)
    speed = db.get_message_by_name("SPEED")
    prot = Protection(speed, smap.integrity["SPEED"])
    frames = [bytes(m.data) for m in msgs if m.arbitration_id == speed.frame_id]
    assert all(f[7] == (8 + 0xB4 + sum(f[:7])) & 0xFF for f in frames) and all(map(prot.frame_ok, frames))

    res = decode_log(write_log(tmp_path / "toyota.blf", msgs), db, smap)
    rep = res.report.as_dict()
    assert res.report.status == "accepted", rep
    assert {p["source"] for p in rep["periods"].values()} == {"log"}
    assert all(24 < p["period_ms"] < 32 for p in rep["periods"].values())
    (a, df), = res.episodes
    assert set(df) == {"t", *CHANNELS}
    truth = tr.metrics(0)
    assert float(df["v"][a.onset - a.start]) == pytest.approx(truth.v0_kmh, abs=1.5)
    pre = slice(0, a.onset - a.start)
    assert df["yaw_rate"][pre].mean() == pytest.approx(35 / 3.6 / 40, rel=0.1)  # left curve: yaw rate > 0
    k = (a.start * 2 + np.arange(len(df["t"])) * 2).clip(max=int(tr.n_frames[0]) - 1)  # grid step -> 10 ms sample
    steer = tr.frames[0, k, OBS_CHANNELS.index("steer")]
    assert df["steer"][0] > 0.3  # positive (left) through the summed coarse angle and fraction
    assert np.median(np.abs(df["steer"] - steer)) < np.deg2rad(0.1)
    braking = slice(a.onset - a.start + 10, a.stop - a.start)
    ax = tr.frames[0, k, OBS_CHANNELS.index("ax")]
    assert df["ax"][braking].mean() < -2.0  # decelerations survive the DBC's raw-count range
    assert np.median(np.abs(df["ax"] - ax)[braking]) < 0.5
    assert set(np.unique(df["f_brake"])) == {0.0, 500.0}  # the brake switch as a proxy
    assert df["f_brake"][a.onset - a.start] == 500.0 and df["f_brake"][0] == 0.0
    w = np.stack([df[f"w_{x}"] for x in ("fl", "fr", "rl", "rr")])
    assert np.nanmin(w) >= 0.0 and np.ptp(w) > 20.0  # offset -67.67 km/h handled; the wheels slow to a stop


@pytest.mark.parametrize("every,status", [(60, "accepted_with_warnings"), (10, "quarantined")])
def test_corrupted_toyota_frames_are_counted_as_checksum_errors(toyota, curve_run, tmp_path, every, status):
    db, smap = toyota
    msgs = _drive(db, smap, curve_run)
    fid = db.get_message_by_name("SPEED").frame_id
    idx = [i for i, m in enumerate(msgs) if m.arbitration_id == fid]
    for i in idx[::every]:
        data = bytearray(msgs[i].data)
        data[5] ^= 0x04  # one bit of SPEED: the byte sum no longer matches
        msgs[i] = can.Message(timestamp=msgs[i].timestamp, arbitration_id=fid, is_extended_id=False,
                              data=bytes(data), channel=0)
    rep = decode_log(write_log(tmp_path / "bad.blf", msgs), db, smap).report.as_dict()
    assert rep["status"] == status, rep
    n = len(idx[::every])
    assert any(f"checksum errors in SPEED: {n}/{len(idx)}" in x for x in rep["warnings"] + rep["reasons"]), rep


def test_the_live_decoder_reads_toyota_frames_and_rejects_a_bad_byte_sum(toyota):
    db, smap = toyota
    channels = tuple(c for c in OBS_CHANNELS if c in smap.channels)
    dec = LiveDecoder(db, smap, channels)
    frame = np.zeros(18)
    frame[OBS_CHANNELS.index("v")], frame[OBS_CHANNELS.index("steer")] = 42.5, -0.2
    for name in ("SPEED", "STEER_ANGLE_SENSOR"):
        plan = MessagePlan(db, smap, name)
        assert dec.feed(can.Message(timestamp=0.01, arbitration_id=plan.msg.frame_id, is_extended_id=False,
                                    data=bytes(plan.encode(0, frame, np.full(4, 3)))))
    assert dec.values[channels.index("v")] == pytest.approx(42.5)
    assert dec.values[channels.index("steer")] == pytest.approx(-0.2, abs=np.deg2rad(0.05))  # coarse + fraction
    plan = MessagePlan(db, smap, "SPEED")
    bad = plan.corrupt(plan.encode(1, frame * 2, np.full(4, 3)))
    assert not dec.feed(can.Message(timestamp=0.02, arbitration_id=plan.msg.frame_id, is_extended_id=False,
                                    data=bytes(bad)))
    assert dec.take_faults() == ["SPEED: checksum"] and dec.values[channels.index("v")] == pytest.approx(42.5)
