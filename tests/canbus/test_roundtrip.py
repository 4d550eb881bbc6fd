"""Encode a simulated run → write a real log with python-can → read it back → decode with cantools."""

import numpy as np
import pytest

from pipeline.canbus.e2e import Protection
from pipeline.canbus.encode import BusFaults, encode_run
from pipeline.canbus.logs import log_format, read_log, write_log
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode


@pytest.fixture(scope="module")
def trace():
    return run_episodes([make_episode("split_friction_straight", 40.0, seed=4, t_brake_s=0.5)],
                        make_controller("abs"))


def _encode(trace, testcar, faults=None):
    db, smap = testcar
    return encode_run(db, smap, trace.frames[0], trace.commands[0], int(trace.n_frames[0]),
                      {"master_pressure": trace.channel("pm")[0]}, start_time=1.7e9, faults=faults)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".asc.gz", ".trc", ".csv", ".mf4"])
def test_log_round_trip_equals_the_simulated_values_within_quantisation(trace, testcar, tmp_path, suffix):
    db, smap = testcar
    msgs = _encode(trace, testcar)
    path = write_log(tmp_path / f"run{suffix}", msgs)
    back = list(read_log(path))
    assert len(back) == len(msgs)
    t0 = back[0].timestamp - (msgs[0].timestamp - 1.7e9)  # ASC stores times relative to the first frame
    checked = set()
    for m in back:
        msg = db.get_message_by_frame_id(m.arbitration_id)
        dec = db.decode_message(m.arbitration_id, m.data, decode_choices=False)
        t = m.timestamp - t0
        k = min(int(t / 0.01 + 1e-6), int(trace.n_frames[0]) - 1)
        for src in smap.channels.values():
            if src.message != msg.name:
                continue
            sig = msg.get_signal_by_name(src.signal)
            got = src.to_channel(dec[src.signal])
            if src.channel in ACTION_CHANNELS:
                want = trace.commands[0, min(int(t / 0.02 + 1e-6), trace.commands.shape[1] - 1),
                                      ACTION_CHANNELS.index(src.channel)]
                assert got == want
            else:
                want = trace.frames[0, k, OBS_CHANNELS.index(src.channel)]
                lo, hi = sig.minimum, sig.maximum
                assert got == pytest.approx(min(max(want, lo), hi), abs=sig.scale * 0.5 + 1e-9), src.channel
            checked.add(src.channel)
        it = smap.integrity.get(msg.name)
        if it:
            assert Protection(msg, it).frame_ok(bytes(m.data))
    assert checked == set(smap.channels)


def test_counters_roll_and_periods_match_the_dbc(trace, testcar):
    db, smap = testcar
    msgs = _encode(trace, testcar)
    by_id = {}
    for m in msgs:
        by_id.setdefault(m.arbitration_id, []).append(m)
    for fid, ms in by_id.items():
        msg = db.get_message_by_frame_id(fid)
        dt = np.diff([m.timestamp for m in ms])
        assert np.median(dt) == pytest.approx(msg.cycle_time / 1000, abs=3e-4)
        it = smap.integrity.get(msg.name)
        if it:
            ctr = [db.decode_message(fid, m.data)[it.counter] for m in ms]
            assert all((b - a) % 16 == 1 for a, b in zip(ctr, ctr[1:], strict=False))
    assert all(a.timestamp <= b.timestamp for a, b in zip(msgs, msgs[1:], strict=False))


def test_bus_faults_drop_frames_and_break_checksums(trace, testcar):
    db, smap = testcar
    clean = _encode(trace, testcar)
    faulty = _encode(trace, testcar, BusFaults(drop=0.05, bad_checksum=0.05, seed=1))
    assert 0.90 * len(clean) < len(faulty) < 0.99 * len(clean)
    bad = 0
    protected = 0
    for m in faulty:
        msg = db.get_message_by_frame_id(m.arbitration_id)
        it = smap.integrity.get(msg.name)
        if it:
            protected += 1
            bad += not Protection(msg, it).frame_ok(bytes(m.data))
    assert 0.02 < bad / protected < 0.09
    assert _encode(trace, testcar, BusFaults(drop=0.05, seed=1))[100].timestamp == \
        _encode(trace, testcar, BusFaults(drop=0.05, seed=1))[100].timestamp  # faults are seeded


def test_writes_are_atomic_and_formats_checked(tmp_path, trace, testcar):
    msgs = _encode(trace, testcar)[:50]

    def broken():
        yield from msgs[:10]
        raise RuntimeError("logger crashed")

    with pytest.raises(RuntimeError):
        write_log(tmp_path / "crash.blf", broken())
    assert list(tmp_path.iterdir()) == []  # nothing half-written, no temp file left
    with pytest.raises(ValueError, match="cannot write CAN log format"):
        write_log(tmp_path / "run.xyz", msgs)
    assert log_format("a/b/run.asc.gz") == ".asc"


def test_every_shared_real_log_reads(fixtures_dir):
    for path in sorted((fixtures_dir / "logs").iterdir()):
        if path.suffix == ".txt":
            continue
        n = sum(1 for _ in read_log(path))
        assert n > 0, path.name


def test_reader_counts_error_remote_fd_and_extended_frames(fixtures_dir):
    from pipeline.canbus.reader import read_frames

    frames, rep = read_frames(fixtures_dir / "logs" / "logfile.asc")
    assert (rep.n_error_frames, rep.n_remote_frames) == (4, 4)
    assert rep.n_fd_frames == 2 and rep.n_extended > 0 and len(frames.t) == 12
    frames, rep = read_frames(fixtures_dir / "logs" / "test_CanFdMessage64.asc")
    assert frames.length.max() == 64 and frames.data.shape[1] == 64


@pytest.mark.parametrize("offset_ms", [9.0, -1.0])
def test_a_decoded_row_holds_the_command_and_the_samples_it_was_decided_from(trace, testcar, tmp_path, offset_ms):
    """The car's controller decides each code from its 50 Hz sample (``trace.frames[:, ::2]``); decoded with the
    default grid offset every row equals that sample within the DBC's resolution and holds that code. A grid just
    before the command frame (-1 ms, the old one) holds samples 10 ms older: the wheel speeds under ``abs`` then
    differ by far more than their resolution."""
    from pipeline.canbus.decode import DecodeParams, decode_log

    db, smap = testcar
    path = write_log(tmp_path / "run.blf", _encode(trace, testcar))
    (a, cols), = decode_log(path, db, smap, DecodeParams(grid_offset_ms=offset_ms)).episodes
    frames = trace.frames[0, :int(trace.n_frames[0]):2]
    codes = np.stack([cols[c] for c in ACTION_CHANNELS], 1)
    n = len(codes)
    # the episode's first row is a control instant of the car: the one whose commands match from there on
    start = next(s for s in range(len(trace.commands[0]) - n + 1)
                 if (trace.commands[0, s:s + n] == codes).all())
    for c in ("v", "w_fl", "w_rr", "ax", "p_fl", "p_rl", "f_brake"):
        err = np.abs(cols[c] - frames[start:start + n, OBS_CHANNELS.index(c)])
        res = db.get_message_by_name(smap.channels[c].message).get_signal_by_name(smap.channels[c].signal).scale
        if offset_ms > 0:
            assert err.max() <= res * 0.5 + 1e-6, c
        elif c.startswith("w_"):
            assert err.max() > 50 * res, c
