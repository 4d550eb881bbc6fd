"""Read a CAN log into frame arrays: one pass through python-can's reader, then numpy.

Error and remote frames are skipped and counted; CAN FD and extended-ID frames are kept (an extended ID is
stored with bit 31 set so it never collides with an 11-bit one). A read that stops early — a reader error, a
BLF whose header promises more bytes or objects than the file holds, or whose last container is cut — is
recorded with the frame position and the frames cut, so the quality gate can report truncation instead of
silently using half a log; so are a BLF header the logger never finalised (:mod:`pipeline.canbus.blf_check`)
and candump lines skipped as not understood. Reader errors are told in this project's words
(:func:`read_error`), never as raw ``struct.error`` / ``UnicodeDecodeError`` texts.
"""

from __future__ import annotations

import gzip
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.canbus.blf_check import check_blf
from pipeline.canbus.logs import BadLines, log_format, read_log

EXT_FLAG = 1 << 31


def frame_key(frame_id: int, extended: bool) -> int:
    """The key of a frame ID on the bus, as this reader keys frames: the ID with ``EXT_FLAG`` for a 29-bit one (a
    standard and an extended frame of the same number are different messages)."""
    return frame_id | EXT_FLAG if extended else frame_id


@dataclass
class Frames:
    """Data frames of one log, time-ordered as read. ``key`` = arbitration ID | EXT_FLAG for 29-bit IDs."""

    t: np.ndarray  #: float64 (N,) s
    key: np.ndarray  #: uint32 (N,)
    length: np.ndarray  #: uint8 (N,) payload bytes
    data: np.ndarray  #: uint8 (N, W), zero-padded to the longest payload
    is_fd: np.ndarray  #: bool (N,)


@dataclass
class ReadReport:
    """What the reader saw besides data frames, and whether it reached the end."""

    n_error_frames: int = 0
    n_remote_frames: int = 0
    n_fd_frames: int = 0
    n_extended: int = 0
    error: str | None = None  #: why reading stopped early
    frames_read: int = 0
    byte_position: int | None = None  #: where reading stopped, when the reader can tell
    file_size: int = 0
    cut_frames: int | None = None  #: frames lost to a cut (BLF: exact from its header, else estimated)
    unfinalised: str | None = None  #: a BLF whose header the logger never finalised: the warning
    bad: BadLines = field(default_factory=BadLines)  #: candump lines skipped as not understood
    notes: list[str] = field(default_factory=list)

    @property
    def truncated(self) -> bool:
        return self.error is not None


def read_frames(path: str | Path, fast: bool = True) -> tuple[Frames, ReadReport]:
    """All data frames of a log (any format python-can reads, ``.gz`` included) and the read report.

    Plain BLF files take the compiled reader (``blf_fast``) unless ``fast`` is False; everything else, and BLF
    objects the fast reader does not know, go through python-can's reader."""
    path = Path(path)
    rep = ReadReport(file_size=path.stat().st_size)
    frames = _read_blf_fast(path, rep) if fast and log_format(path) == ".blf" and not path.name.lower().endswith(
        ".gz") else None
    if frames is None:
        frames = _read_python_can(path, rep)
    rep.frames_read = len(frames.t)
    if log_format(path) == ".blf" and not path.name.lower().endswith(".gz"):
        found = check_blf(path, rep.frames_read + rep.n_error_frames + rep.n_remote_frames)
        rep.error = found.error if found.byte_position == 0 else rep.error or found.error  # header: its own words
        rep.byte_position = found.byte_position if rep.byte_position is None else rep.byte_position
        rep.cut_frames, rep.unfinalised, rep.notes = found.cut_frames, found.unfinalised, rep.notes + found.notes
    _check_asc_end(path, rep)
    rep.n_fd_frames = int(frames.is_fd.sum())
    rep.n_extended = int((frames.key & np.uint32(EXT_FLAG) != 0).sum())
    return frames, rep


def _read_python_can(path: Path, rep: ReadReport) -> Frames:
    """Frames through python-can's reader for the suffix; a reader error ends the read and is recorded."""
    ts: list[float] = []
    keys: list[int] = []
    datas: list[bytes] = []
    fd: list[bool] = []
    add_t, add_k, add_d, add_fd = ts.append, keys.append, datas.append, fd.append  # the hot loop: no lookups
    try:
        for m in read_log(path, rep.bad):
            if m.is_error_frame or m.is_remote_frame:
                if m.is_error_frame:
                    rep.n_error_frames += 1
                else:
                    rep.n_remote_frames += 1
                continue
            add_t(m.timestamp)
            add_k(m.arbitration_id | EXT_FLAG if m.is_extended_id else m.arbitration_id)
            add_d(m.data)
            add_fd(m.is_fd)
    except Exception as exc:  # readers raise many types on garbage: struct.error, zlib.error, IndexError, ...
        if not ts and "cannot read CAN log format" in str(exc):
            raise
        rep.error = read_error(exc)
    return _to_arrays(ts, keys, datas, fd)


def read_error(exc: BaseException) -> str:
    """Why a reader stopped, in one line of this project's words (never a raw ``struct.error`` or
    ``UnicodeDecodeError`` text)."""
    if isinstance(exc, UnicodeDecodeError):
        return f"not text: byte 0x{exc.object[exc.start]:02x} at offset {exc.start} is not {exc.encoding}"
    if isinstance(exc, struct.error):
        return "a record is cut or corrupt (shorter than its header says)"
    if isinstance(exc, zlib.error):
        return "compressed data is corrupt (does not inflate)"
    if isinstance(exc, EOFError):
        return "truncated: the compressed stream ends early"
    if isinstance(exc, gzip.BadGzipFile):
        return "not a gzip file (its name ends in .gz)"
    if isinstance(exc, (ValueError, FileNotFoundError)):
        return str(exc)
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _read_blf_fast(path: Path, rep: ReadReport) -> Frames | None:
    from pipeline.canbus.blf_fast import read_blf_arrays

    try:
        out = read_blf_arrays(path)
    except Exception as exc:  # unreadable header: report like the python-can path does
        rep.error = read_error(exc)
        return Frames(np.zeros(0), np.zeros(0, np.uint32), np.zeros(0, np.uint8), np.zeros((0, 8), np.uint8),
                      np.zeros(0, bool))
    if out is None:
        return None
    t, key, length, data, is_fd, rep.n_error_frames, rep.n_remote_frames, rep.error = out
    return Frames(t, key, length, data, is_fd)


def _check_asc_end(path: Path, rep: ReadReport) -> None:
    """An ASC log ends with ``End TriggerBlock``; without it the file was cut (python-can skips a cut line)."""
    if log_format(path) != ".asc" or path.name.endswith(".gz") or rep.error or not rep.frames_read:
        return
    with open(path, "rb") as f:
        f.seek(max(rep.file_size - 256, 0))
        tail = f.read()
    if b"End TriggerBlock" not in tail:
        rep.error = "truncated: no End TriggerBlock at the end of the ASC file"
        rep.byte_position = rep.file_size


def _to_arrays(ts: list[float], keys: list[int], datas: list[bytes], fd: list[bool]) -> Frames:
    n = len(ts)
    length = np.fromiter(map(len, datas), dtype=np.uint8, count=n)
    width = int(length.max()) if n else 8
    data = np.zeros((n, max(width, 8)), dtype=np.uint8)
    for ln in np.unique(length):
        idx = np.flatnonzero(length == ln)
        if ln == 0:
            continue
        chunk = b"".join(datas[i] for i in idx) if len(idx) < n else b"".join(datas)
        data[idx, :ln] = np.frombuffer(chunk, dtype=np.uint8).reshape(len(idx), ln)
    return Frames(np.asarray(ts, dtype=np.float64), np.asarray(keys, dtype=np.uint32), length, data,
                  np.asarray(fd, dtype=bool))
