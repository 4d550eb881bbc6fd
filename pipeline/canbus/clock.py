"""A log's clock: the absolute (epoch) time of its time zero, when the logger wrote one, and where it came from.

Frames keep the reader's own clock (python-can reads ASC timestamps relative to the measurement start); this
module says how to turn that clock into epoch seconds, or why it cannot:

- ASC: the ``date`` header (the measurement start, which ASC timestamps count from). The header carries no
  time zone; it is read as UTC, as :func:`pipeline.canbus.logs.write_log` writes it (CANoe writes the logging
  PC's local time: shift by its UTC offset);
- BLF, and any format whose timestamps are already epoch seconds (candump, TRC with ``$STARTTIME``, ...): the
  timestamps themselves (from 2000-01-01 on);
- otherwise none: the logger wrote no absolute start time, or an ASC ``date`` header that is not understood
  (each its own reason).

The header is read as UTF-8, else cp1252 (CANoe on a German PC writes the ANSI code page: ``Mär``).
"""

from __future__ import annotations

import gzip
import re
from datetime import datetime, timezone
from pathlib import Path

from pipeline.canbus.logs import log_format

EPOCH_MIN_S = 946684800.0  #: 2000-01-01T00:00:00Z: timestamps from here on are taken as epoch seconds
_HEADER_LINES = 20  #: an ASC header's ``date`` line is among its first lines
_GERMAN_MONTHS = {"Mär": "Mar", "Mai": "May", "Okt": "Oct", "Dez": "Dec"}


def log_clock(path: str | Path, t_first: float) -> tuple[float | None, str]:
    """``(epoch_of_zero, source)`` of the log at ``path`` whose first frame is at ``t_first`` (s, reader clock):
    epoch = ``epoch_of_zero + t``; ``epoch_of_zero`` is ``None`` when the log has no absolute time (or one that
    cannot be read), and ``source`` then says why."""
    fmt = log_format(path)
    start, header = _asc_start(Path(path)) if fmt == ".asc" else (None, None)
    if start is not None:
        return start, "asc header date (read as UTC)"
    if t_first >= EPOCH_MIN_S:
        return 0.0, "blf header" if fmt == ".blf" else "log timestamps"
    if header is not None:
        return None, (f"none: date header not understood: {header!r} (expected e.g. 'Tue Nov 14 10:13:20.005 pm "
                      f"2023' or 'Di Mär 04 09:00:00 2024')")
    what = "an ASC without a date header" if fmt == ".asc" else f"{fmt or 'log'} timestamps from {t_first:.3f} s"
    return None, f"none: the logger wrote no absolute start time ({what})"


def _asc_start(path: Path) -> tuple[float | None, str | None]:
    """Epoch seconds of an ASC log's ``date`` header (read as UTC) and the header's date text; ``(None, text)``
    when the date is not understood, ``(None, None)`` without a ``date`` line."""
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    try:
        with opener(path, "rb") as f:
            head = [_text(line) for _, line in zip(range(_HEADER_LINES), f, strict=False)]
    except OSError:  # unreadable: the reader's finding to report, not the clock's
        return None, None
    for line in head:
        m = re.match(r"date\s+\w+\s+(.+)$", line.strip(), re.IGNORECASE)
        if m:
            return _asc_datetime(m.group(1)), line.strip()
    return None, None


def _text(raw: bytes) -> str:
    """A header line's text: UTF-8, else the Windows ANSI code page cp1252 that CANoe writes on a German PC
    (``Mär`` is byte 0xE4), else latin-1 (which decodes any byte)."""
    for encoding in ("utf-8", "cp1252"):
        try:
            return raw.decode(encoding)
        except UnicodeDecodeError:
            continue
    return raw.decode("latin-1")


def _asc_datetime(text: str) -> float | None:
    """``Nov 14 22:13:20.000 2023`` (also 12-hour with am/pm, German month names) -> epoch s, as UTC; None when
    not understood."""
    for de, en in _GERMAN_MONTHS.items():
        text = text.replace(de, en)
    for fmt in ("%b %d %H:%M:%S.%f %Y", "%b %d %H:%M:%S %Y", "%b %d %I:%M:%S.%f %p %Y", "%b %d %I:%M:%S %p %Y"):
        try:
            return datetime.strptime(text, fmt).replace(tzinfo=timezone.utc).timestamp()
        except ValueError:
            continue
    return None
