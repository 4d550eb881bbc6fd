"""Reading and writing CAN logs through python-can, one format per file suffix, written atomically.

python-can's ``can.Logger`` / ``can.LogReader`` pick the writer/reader by suffix (``.blf .asc .log .trc .csv
.mf4``, optionally ``.gz``); this module adds the atomic write (temp file + rename, so a crash never leaves a
partial log) and a clear error for unsupported formats. An ASC is read as latin-1, which takes every byte: CANoe
writes its header in the PC's ANSI code page (cp1252 on a German PC: ``date Mo Mär 04 ...``), frame lines are
ASCII.
"""

from __future__ import annotations

import gzip
from collections.abc import Iterable, Iterator
from datetime import datetime, timezone
from pathlib import Path

import can

from pipeline.fileio import atomic_path

WRITE_FORMATS = (".blf", ".asc", ".log", ".trc", ".csv", ".mf4")
READ_FORMATS = (".blf", ".asc", ".log", ".trc", ".csv", ".mf4")


def log_format(path: str | Path) -> str:
    """The log format of a path by its suffix, ignoring a trailing ``.gz`` (e.g. ``".asc"``)."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    return suffixes[-1] if suffixes else ""


def write_log(path: str | Path, messages: Iterable[can.Message]) -> Path:
    """Write ``messages`` to a log whose format follows the suffix; atomic (temp file + rename)."""
    path = Path(path)
    fmt = log_format(path)
    if fmt not in WRITE_FORMATS:
        raise ValueError(f"cannot write CAN log format {fmt or path.name!r}; supported: {', '.join(WRITE_FORMATS)}")
    with atomic_path(path) as tmp:
        first = None
        with can.Logger(str(tmp)) as writer:
            for msg in messages:
                first = msg.timestamp if first is None else first
                writer.on_message_received(msg)
        if fmt == ".asc" and not path.name.lower().endswith(".gz"):
            _asc_date_from_data(tmp, first)
    return path


def _asc_date_from_data(path: Path, first: float | None) -> None:
    """python-can dates an ASC header with the wall clock; date it by its first frame instead, so the same
    frames always give the same file."""
    text = path.read_text()
    if first is None or not text.startswith("date "):
        return
    stamp = datetime.fromtimestamp(first, tz=timezone.utc)
    header = stamp.strftime("%a %b %d %H:%M:%S.") + f"{stamp.microsecond // 1000:03d} {stamp.year}"
    path.write_text(f"date {header}" + text[text.index("\n"):])


def read_log(path: str | Path) -> Iterator[can.Message]:
    """Iterate the messages of a log file (any format python-can reads)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CAN log not found: {path}")
    fmt = log_format(path)
    if fmt not in READ_FORMATS:
        raise ValueError(f"cannot read CAN log format {fmt or path.name!r}; supported: {', '.join(READ_FORMATS)}")
    if fmt == ".asc":  # python-can would open it with the locale's encoding (UTF-8): a cp1252 header stops it
        opener = gzip.open if path.name.lower().endswith(".gz") else open
        with opener(path, "rt", encoding="latin-1") as f:
            yield from can.ASCReader(f)
        return
    yield from can.LogReader(str(path))
