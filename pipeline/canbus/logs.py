"""Reading and writing CAN logs through python-can, one format per file suffix, written atomically.

python-can's ``can.Logger`` / ``can.LogReader`` pick the writer/reader by suffix (``.blf .asc .log .trc .csv
.mf4``, optionally ``.gz``); this module adds the atomic write (temp file + rename, so a crash never leaves a
partial log) and a clear error for unsupported formats.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import can

from pipeline.fileio import atomic_path

WRITE_FORMATS = (".blf", ".asc", ".log", ".trc", ".csv")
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
    with atomic_path(path) as tmp, can.Logger(str(tmp)) as writer:
        for msg in messages:
            writer.on_message_received(msg)
    return path


def read_log(path: str | Path) -> Iterator[can.Message]:
    """Iterate the messages of a log file (any format python-can reads)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CAN log not found: {path}")
    fmt = log_format(path)
    if fmt not in READ_FORMATS:
        raise ValueError(f"cannot read CAN log format {fmt or path.name!r}; supported: {', '.join(READ_FORMATS)}")
    yield from can.LogReader(str(path))
