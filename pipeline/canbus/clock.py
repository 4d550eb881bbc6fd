"""A log's clock: the absolute (epoch) time of its time zero, when the logger wrote one, and where it came from.

Frames keep the reader's own clock (python-can reads ASC timestamps relative to the measurement start); this
module says how to turn that clock into epoch seconds, or why it cannot:

- ASC: the ``date`` header (the measurement start, which ASC timestamps count from). The header carries no
  time zone; it is read as UTC, as :func:`pipeline.canbus.logs.write_log` writes it (CANoe writes the logging
  PC's local time: shift by its UTC offset);
- BLF, and any format whose timestamps are already epoch seconds (candump, TRC with ``$STARTTIME``, ...): the
  timestamps themselves (from 2000-01-01 on);
- otherwise none: the logger wrote no absolute start time.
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
    epoch = ``epoch_of_zero + t``; ``epoch_of_zero`` is ``None`` when the log has no absolute time, and
    ``source`` then says why."""
    fmt = log_format(path)
    if fmt == ".asc":
        start = _asc_start(Path(path))
        if start:
            return start, "asc header date (read as UTC)"
    if t_first >= EPOCH_MIN_S:
        return 0.0, "blf header" if fmt == ".blf" else "log timestamps"
    what = "an ASC without a date header" if fmt == ".asc" else f"{fmt or 'log'} timestamps from {t_first:.3f} s"
    return None, f"none: the logger wrote no absolute start time ({what})"


def _asc_start(path: Path) -> float | None:
    """Epoch seconds of an ASC log's ``date`` header (read as UTC); None without one."""
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    try:
        with opener(path, "rt", errors="replace") as f:
            head = [line for _, line in zip(range(_HEADER_LINES), f, strict=False)]
    except OSError:  # unreadable: the reader's finding to report, not the clock's
        return None
    for line in head:
        m = re.match(r"date\s+\w+\s+(.+)$", line.strip(), re.IGNORECASE)
        if m:
            return _asc_datetime(m.group(1))
    return None


def _asc_datetime(text: str) -> float | None:
    """``Nov 14 22:13:20.000 2023`` (also 12-hour with am/pm, German month names) -> epoch s, as UTC."""
    for de, en in _GERMAN_MONTHS.items():
        text = text.replace(de, en)
    for fmt in ("%b %d %H:%M:%S.%f %Y", "%b %d %H:%M:%S %Y", "%b %d %I:%M:%S.%f %p %Y", "%b %d %I:%M:%S %p %Y"):
        try:
            return datetime.strptime(text, fmt).replace(tzinfo=timezone.utc).timestamp()
        except ValueError:
            continue
    return None
