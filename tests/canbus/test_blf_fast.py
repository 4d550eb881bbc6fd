"""The compiled BLF reader returns exactly what python-can's BLFReader yields."""

import numpy as np
import pytest

from pipeline.canbus.encode import BusFaults, encode_run
from pipeline.canbus.logs import write_log
from pipeline.canbus.reader import read_frames
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode


def _same(path):
    fast, rf = read_frames(path, fast=True)
    slow, rs = read_frames(path, fast=False)
    assert len(fast.t) == len(slow.t)
    assert np.allclose(fast.t, slow.t, rtol=0, atol=1e-8)
    assert np.array_equal(fast.key, slow.key) and np.array_equal(fast.length, slow.length)
    w = min(fast.data.shape[1], slow.data.shape[1])
    assert np.array_equal(fast.data[:, :w], slow.data[:, :w]) and np.array_equal(fast.is_fd, slow.is_fd)
    assert (rf.n_error_frames, rf.n_remote_frames) == (rs.n_error_frames, rs.n_remote_frames)
    assert (rf.error is None) == (rs.error is None), (rf.error, rs.error)
    return fast, rf


def test_fast_reader_equals_python_can_on_the_shared_blf_fixtures(fixtures_dir):
    for path in sorted((fixtures_dir / "logs").glob("*.blf")):
        _same(path)


def test_fast_reader_equals_python_can_on_our_logs_whole_and_cut(testcar, tmp_path):
    db, smap = testcar
    tr = run_episodes([make_episode("low_adhesion_straight", 60.0, seed=1)], make_controller("abs"))
    msgs = encode_run(db, smap, tr.frames[0], tr.commands[0], int(tr.n_frames[0]), start_time=1.7e9,
                      faults=BusFaults(drop=0.01, seed=2))
    path = write_log(tmp_path / "run.blf", msgs)
    frames, rep = _same(path)
    assert len(frames.t) == len(msgs) and rep.error is None
    raw = path.read_bytes()
    for frac in (0.2, 0.5, 0.9):
        cut = tmp_path / f"cut{frac}.blf"
        cut.write_bytes(raw[: int(len(raw) * frac)])
        _, rep = _same(cut)
        assert rep.error is not None and "truncated" in rep.error


def test_fast_reader_handles_a_long_multi_container_log(testcar, tmp_path):
    db, smap = testcar
    tr = run_episodes([make_episode("high_adhesion_straight", 100.0, seed=1)], make_controller("rule"))
    one = encode_run(db, smap, tr.frames[0], tr.commands[0], int(tr.n_frames[0]))
    import can

    msgs = [can.Message(timestamp=1.7e9 + 10 * k + m.timestamp, arbitration_id=m.arbitration_id,
                        is_extended_id=bool(k % 2), data=m.data, channel=0) for k in range(12) for m in one]
    path = write_log(tmp_path / "long.blf", msgs)
    frames, _ = _same(path)
    assert len(frames.t) == len(msgs) > 30_000
    assert (frames.key >= 1 << 31).sum() == len(one) * 6  # extended IDs kept apart


def test_unreadable_header(tmp_path):
    bad = tmp_path / "bad.blf"
    bad.write_bytes(b"NOPE" + b"\0" * 200)
    frames, rep = read_frames(bad)
    assert len(frames.t) == 0 and rep.error
    pytest.importorskip("can")
