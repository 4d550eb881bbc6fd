"""Reading and writing CAN logs through python-can, one format per file suffix, written atomically.

python-can's ``can.Logger`` / ``can.LogReader`` pick the writer/reader by suffix (``.blf .asc .log .trc .csv
.mf4``, optionally ``.gz``); this module adds the atomic write (temp file + rename, so a crash never leaves a
partial log) and a clear error for unsupported formats. Text logs are read here line by line (python-can's
parser per format): an unparseable line is named by file and line, and in a candump log skipped and counted
(one frame per line). An ASC is read as latin-1, which takes every byte: CANoe writes its header in the PC's ANSI
code page (cp1252 on a German PC: ``date Mo Mär 04 ...``), frame lines are ASCII; the others as UTF-8, a byte
that is not making only its own line unparseable.
"""

from __future__ import annotations

import gzip
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TextIO

import can

from pipeline.fileio import atomic_path

WRITE_FORMATS = (".blf", ".asc", ".log", ".trc", ".csv", ".mf4")
READ_FORMATS = (".blf", ".asc", ".log", ".trc", ".csv", ".mf4")
#: text formats, read here line by line (python-can's reader for each)
TEXT_READERS = {".asc": can.ASCReader, ".log": can.CanutilsLogReader, ".trc": can.TRCReader, ".csv": can.CSVReader}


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


@dataclass
class BadLines:
    """Lines of a candump log that are not frames (a bad ID, garbage): skipped, counted, the first one kept."""

    count: int = 0
    first_line: int = 0  #: 1-based
    first_text: str = ""

    def add(self, line_no: int, text: str) -> None:
        if not self.count:
            self.first_line, self.first_text = line_no, text.strip()[:60]
        self.count += 1

    def text(self) -> str:
        return (f"{self.count} line(s) not understood and skipped, first at line {self.first_line}: "
                f"{self.first_text!r}")


class _Lines:
    """A text file's lines, numbered as python-can's text readers take them (``for line in file``)."""

    def __init__(self, f: TextIO) -> None:
        self.f, self.n, self.last = f, 0, ""
        self.broken: BaseException | None = None  #: the file itself failed (a cut .gz stream, an I/O error)

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        try:
            self.last = next(self.f)
        except StopIteration:
            raise
        except Exception as exc:
            self.broken = exc
            raise
        self.n += 1
        return self.last

    def close(self) -> None:
        self.f.close()


def read_log(path: str | Path, bad: BadLines | None = None) -> Iterator[can.Message]:
    """Iterate the messages of a log file (any format python-can reads).

    Text formats are read line by line with their line numbers: a line python-can cannot parse raises a
    ``ValueError`` naming the file and line, except in a candump log given ``bad``, where it is skipped and
    counted there (a cut last line still raises: the log is truncated). Bytes that are not UTF-8 text make
    their line unparseable instead of stopping the file with a ``UnicodeDecodeError``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CAN log not found: {path}")
    fmt = log_format(path)
    if fmt not in READ_FORMATS:
        raise ValueError(f"cannot read CAN log format {fmt or path.name!r}; supported: {', '.join(READ_FORMATS)}")
    if fmt not in TEXT_READERS:
        yield from can.LogReader(str(path))
        return
    # python-can would open a text log with the locale's encoding (UTF-8): a cp1252 ASC header stops it
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    with opener(path, "rt", encoding="latin-1" if fmt == ".asc" else "utf-8", errors="surrogateescape") as f:
        lines, good = _Lines(f), 0
        while True:
            try:
                for msg in TEXT_READERS[fmt](lines):
                    good += 1
                    yield msg
                return
            except Exception as exc:  # python-can's parsers raise ValueError, IndexError, KeyError, ...
                if lines.broken is not None:
                    raise
                if good and not lines.last.endswith("\n"):
                    raise ValueError(f"{path.name}: truncated: the last line ({lines.n}) is cut") from exc
                if fmt != ".log" or bad is None:
                    raise ValueError(f"{path.name}: line {lines.n} not understood: {lines.last.strip()[:60]!r}"
                                     ) from exc
                bad.add(lines.n, lines.last)  # candump: one frame per line, the next line starts afresh
