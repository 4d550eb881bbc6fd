"""Hostile logs, made from a real log the project's encoder wrote (python-can writers): an unfinalised BLF header
(a killed logger), whole and cut to 20 %; error and remote frames at 20 %; a candump line with a bad ID or bytes
that are not text; files that are not logs at all. Each case: its exact warning or quarantine reason, the rest of
the log decoded, no raw library text (``UnicodeDecodeError``, ``unpack requires a buffer``) and the input file
unaltered."""

from __future__ import annotations

import json
import re
import struct

import can
import pytest

from pipeline.canbus.decode import decode_log
from pipeline.canbus.logs import read_log, write_log
from pipeline.canbus.quality import ACCEPTED, QUARANTINED, WARNINGS
from pipeline.canbus.reader import read_frames
from pipeline.cli import main
from tests.hostile.made_logs import braking_run, hashes

UNFINALISED = ("BLF header never finalised (no file size or object count: the logger did not close the file); "
               "frames it had not written yet are missing, how many is unknown")
RAW_TEXTS = ("unpack requires", "codec can't decode", "UnicodeDecodeError", "struct.error")
BLF_OBJECT_BYTES = 48  #: a classic CAN_MESSAGE object in python-can's BLF: base header, v1 header, body


@pytest.fixture(scope="module")
def msgs(testcar):
    return braking_run(testcar)


def _decode(path, testcar):
    """Decode ``path``; the file is the same bytes after; no raw library text in the report."""
    before = hashes(path)
    res = decode_log(path, *testcar)
    assert hashes(path) == before
    rep = res.report.as_dict()
    assert not any(t in x for t in RAW_TEXTS for x in rep["reasons"] + rep["warnings"]), rep
    return res, rep


def _unfinalised(data: bytes) -> bytes:
    """The BLF with the header a logger killed before closing leaves: file size 0, 0 objects."""
    out = bytearray(data)
    struct.pack_into("<QQL", out, 16, 0, 0, 0)  # file size, uncompressed size, object count
    return bytes(out)


def test_an_unfinalised_blf_is_flagged_and_decoded(msgs, testcar, tmp_path):
    path = tmp_path / "unfinalised.blf"
    path.write_bytes(_unfinalised(write_log(tmp_path / "run.blf", msgs).read_bytes()))
    res, rep = _decode(path, testcar)
    assert rep["status"] == WARNINGS and rep["incomplete"] == [UNFINALISED] and rep["warnings"] == [UNFINALISED]
    assert rep["counts"]["frames"] == len(msgs) and "cut_frames" not in rep["counts"] and len(res.episodes) == 1


def test_an_unfinalised_blf_cut_to_20_percent_counts_its_cut_frames(msgs, testcar, tmp_path):
    data = _unfinalised(write_log(tmp_path / "run.blf", msgs).read_bytes())
    path = tmp_path / "cut.blf"
    path.write_bytes(data[: len(data) // 5])
    res, rep = _decode(path, testcar)
    assert rep["status"] == WARNINGS and rep["incomplete"][0] == UNFINALISED, rep
    m = re.fullmatch(r"read stopped early after (\d+) frames at byte (\d+): truncated: the object at byte 144 is cut "
                     r"by the end of the file; about (\d+) frames cut there \(more may have followed\)",
                     rep["incomplete"][1])
    assert m and len(rep["incomplete"]) == 2, rep["incomplete"]
    read, at, cut = map(int, m.groups())
    assert read == rep["counts"]["frames"] and at == len(data) // 5 and cut == rep["counts"]["cut_frames"]
    assert abs(cut - (len(msgs) - read)) <= 0.01 * len(msgs)  # one container: estimated at its bytes per frame
    assert not res.episodes  # cut before the car stopped


def test_a_killed_python_can_logger_is_flagged_whole_and_cut(msgs, testcar, tmp_path):
    """python-can's BLF writer never stopped: its placeholder header (size 144, 0 objects) stays, the frames it
    still buffered are lost, the containers it flushed are whole."""
    path = tmp_path / "killed.blf"
    writer = can.BLFWriter(str(path), max_container_size=16 * 1024)
    for m in msgs:
        writer.on_message_received(m)
    writer.file.close()  # the process dies: no stop(), no final header, no last container
    res, rep = _decode(path, testcar)
    assert rep["status"] == WARNINGS and rep["incomplete"] == [UNFINALISED], rep
    assert rep["counts"]["frames"] == (len(msgs) * BLF_OBJECT_BYTES // (16 * 1024)) * 16 * 1024 // BLF_OBJECT_BYTES
    cut = tmp_path / "killed20.blf"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 5])
    _, rep = _decode(cut, testcar)
    assert rep["incomplete"][0] == UNFINALISED and "truncated: the object at byte 144 is cut" in rep["incomplete"][1]
    # the cut container held 16 KiB of frames (341 whole ones): those read and those counted as cut make it up
    assert abs(rep["counts"]["frames"] + rep["counts"]["cut_frames"] - 16 * 1024 // BLF_OBJECT_BYTES) <= 1


def test_a_finalised_blf_cut_to_20_percent_counts_exactly(msgs, testcar, tmp_path):
    data = write_log(tmp_path / "run.blf", msgs).read_bytes()
    path = tmp_path / "cut.blf"
    path.write_bytes(data[: len(data) // 5])
    _, rep = _decode(path, testcar)
    n = rep["counts"]["frames"]
    assert rep["counts"]["cut_frames"] == len(msgs) - n > 0
    assert rep["incomplete"] == [f"read stopped early after {n} frames at byte {len(data) // 5}: truncated: header "
                                 f"declares {len(data)} bytes, file has {len(data) // 5}; {len(msgs) - n} of "
                                 f"{len(msgs)} frames cut"]


def _with(msgs, kind: str, every: int) -> list[can.Message]:
    """``msgs`` with an error frame (or a remote frame of the same ID) after every ``every``-th frame."""
    extra = [can.Message(timestamp=m.timestamp + 1e-5, is_error_frame=True, channel=0) if kind == "error" else
             can.Message(timestamp=m.timestamp + 1e-5, arbitration_id=m.arbitration_id, is_remote_frame=True, dlc=8,
                         channel=0) for m in msgs[::every]]
    return sorted(msgs + extra, key=lambda m: m.timestamp)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
@pytest.mark.parametrize("kind", ["error", "remote"])
def test_error_and_remote_frames_at_20_percent_warn(msgs, testcar, tmp_path, suffix, kind):
    path = write_log(tmp_path / f"run{suffix}", _with(msgs, kind, 4))
    res, rep = _decode(path, testcar)
    n = len(msgs[::4])
    assert rep["counts"][f"{kind}_frames"] == n and n / (len(msgs) + n) == pytest.approx(0.2, abs=0.001)
    assert rep["status"] == WARNINGS and rep["warnings"] == [f"{kind} frames in log: {n}/{len(msgs) + n}"], rep
    assert len(res.episodes) == 1


@pytest.mark.parametrize("kind", ["error", "remote"])
def test_a_few_error_or_remote_frames_stay_below_the_warning(msgs, testcar, tmp_path, kind):
    path = write_log(tmp_path / "run.blf", _with(msgs, kind, 200))  # 0.5 %
    _, rep = _decode(path, testcar)
    assert rep["counts"][f"{kind}_frames"] == len(msgs[::200]) and rep["status"] == ACCEPTED, rep


def _candump_with(msgs, tmp_path, line: int, edit) -> tuple:
    """A candump log of ``msgs`` whose line ``line`` (0-based) is replaced by ``edit(line bytes)``."""
    lines = write_log(tmp_path / "clean.log", msgs).read_bytes().splitlines(keepends=True)
    lines[line] = edit(lines[line])
    path = tmp_path / "bad.log"
    path.write_bytes(b"".join(lines))
    return path, lines[line]


def test_a_candump_line_with_a_bad_id_is_skipped_and_the_rest_decoded(msgs, testcar, tmp_path):
    path, bad = _candump_with(msgs, tmp_path, 300, lambda b: re.sub(rb"can0 [0-9A-F]+#", b"can0 XYZ#", b))
    res, rep = _decode(path, testcar)
    assert rep["counts"]["frames"] == len(msgs) - 1 and rep["counts"]["bad_lines"] == 1
    text = f"1 line(s) not understood and skipped, first at line 301: {bad.decode().strip()[:60]!r}"
    assert rep["status"] == WARNINGS and text in rep["warnings"] and len(res.episodes) == 1, rep
    with pytest.raises(ValueError, match=r"^bad\.log: line 301 not understood: '\(1700000000\.\d+\) can0 XYZ#"):
        list(read_log(path))  # without a place to count skipped lines: one line naming the file and line


def test_a_candump_line_with_bytes_that_are_not_text_is_skipped(msgs, testcar, tmp_path):
    path, _ = _candump_with(msgs, tmp_path, 105, lambda b: b[:12] + b"\xff\xfe" + b[14:])
    res, rep = _decode(path, testcar)
    assert rep["counts"]["frames"] == len(msgs) - 1 and len(res.episodes) == 1
    assert any(w.startswith("1 line(s) not understood and skipped, first at line 106: ") for w in rep["warnings"])


def test_a_candump_log_cut_mid_line_is_truncated_not_a_bad_line(msgs, testcar, tmp_path):
    lines = write_log(tmp_path / "clean.log", msgs).read_text().splitlines(keepends=True)
    path = tmp_path / "cut.log"
    path.write_text("".join(lines[:500]) + lines[500][:10])
    _, rep = _decode(path, testcar)
    assert rep["incomplete"] == ["read stopped early after 500 frames: cut.log: truncated: the last line (501) is cut"]
    assert "bad_lines" not in rep["counts"]


@pytest.mark.parametrize("name,reason", [
    ("noise.log", r"no data frames in the log: \d+ line\(s\) not understood and skipped, first at line 1: '.*'"),
    ("noise.csv", r"read stopped early after 0 frames: noise\.csv: line 2 not understood: '.*'"),
    ("noise.blf", r"read stopped early after 0 frames at byte 0: not a BLF log: no LOGG signature at its start"),
    ("short.blf", r"read stopped early after 0 frames at byte 0: not a BLF log: 24 bytes, shorter than the 72-byte "
                  r"header"),
])
def test_files_that_are_not_logs_are_quarantined_in_plain_words(testcar, tmp_path, name, reason):
    path = tmp_path / name
    path.write_bytes(b"LOGG" + bytes(20) if name == "short.blf" else
                     (b"timestamp,arbitration_id\n" if name.endswith(".csv") else b"") + bytes(range(256)) * 40)
    _, rep = _decode(path, testcar)
    assert rep["status"] == QUARANTINED and len(rep["reasons"]) == 1 and re.fullmatch(reason, rep["reasons"][0]), rep


@pytest.mark.parametrize("fast", [True, False])
def test_both_blf_readers_say_why_in_plain_words(tmp_path, fast):
    path = tmp_path / "short.blf"
    path.write_bytes(b"LOGG" + bytes(20))
    frames, rep = read_frames(path, fast=fast)
    assert len(frames.t) == 0 and rep.error == "not a BLF log: 24 bytes, shorter than the 72-byte header"


def test_decode_names_incomplete_logs_and_lists_findings_in_the_report(msgs, testcar, tmp_path, capsys):
    raw = tmp_path / "raw"
    data = _unfinalised(write_log(raw / "unfinalised.blf", msgs).read_bytes())
    (raw / "unfinalised.blf").write_bytes(data[: len(data) // 5])
    write_log(raw / "errors.asc", _with(msgs, "error", 4))
    _candump_with(msgs, raw, 300, lambda b: re.sub(rb"can0 [0-9A-F]+#", b"can0 XYZ#", b))
    (raw / "clean.log").unlink()
    (raw / "noise.log").write_bytes(bytes(range(256)) * 40)
    before = hashes(raw)
    capsys.readouterr()
    assert main(["decode", str(raw), "--out", str(tmp_path / "ds"), "--no-track"]) == 0
    out = capsys.readouterr().out
    assert hashes(raw) == before
    assert "4 logs: 0 accepted, 3 with warnings, 1 quarantined -> 2 episodes" in out
    assert f"  incomplete raw/unfinalised.blf: {UNFINALISED}\n" in out
    assert "  incomplete raw/unfinalised.blf: read stopped early after " in out
    assert "  quarantined raw/noise.log: no data frames in the log: " in out
    q = {r["path"]: r for r in json.loads((tmp_path / "ds" / "quality.json").read_text())["logs"]}
    n = len(msgs[::4])
    assert q["raw/errors.asc"]["warnings"] == [f"error frames in log: {n}/{len(msgs) + n}"]
    assert q["raw/bad.log"]["counts"]["bad_lines"] == 1 and q["raw/unfinalised.blf"]["counts"]["cut_frames"] > 0
    md = (tmp_path / "ds" / "quality.md").read_text()
    assert f"error frames in log: {n}/{len(msgs) + n}" in md and "BLF header never finalised" in md
