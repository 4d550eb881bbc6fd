"""A message's send period, and where it came from: the signal map, the DBC, or the log itself.

Order: a ``messages: {NAME: {period_ms: ...}}`` override in the signal map (``map``); the DBC's
``GenMsgCycleTime`` (``dbc``); the robust median of the message's inter-arrival times in this log (``log``);
otherwise ``DEFAULT_PERIOD_S`` (``default``). Real production DBCs often carry no cycle times, and a wrong
period turns ordinary frames into gaps (the gap check and the hold expiry are both counted in periods).

The log's median is measured on the message's own intervals: pauses longer than ``PAUSE_FACTOR`` times the
median of all its intervals (a logger pause, a sender asleep) are left out, so a slow message (every 2 s, say)
keeps its own period. A stated period is warned about when the frames arrive more than ``MISMATCH`` times
more or less often than it says (both ways: every 5 ms against a stated 10 ms, or every 20 ms).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from cantools.database.can import Message

from pipeline.canbus.dbc import cycle_time_s

DEFAULT_PERIOD_S = 0.01  #: period assumed when neither map, DBC nor log tells (s)
MIN_INTERVALS = 9  #: inter-arrival times (10 frames) needed to take the period from the log
MISMATCH = 1.5  #: ratio (either way) between the stated period and the log's median that is warned about
PAUSE_FACTOR = 3.0  #: an interval longer than this many times the median interval is a pause, not the period


@dataclass(frozen=True)
class Period:
    """One message's period (s), its source (``map | dbc | log | default``) and the log's median (s)."""

    seconds: float
    source: str
    log_median_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """For ``quality.json``: milliseconds, rounded to the microsecond."""
        med = None if self.log_median_s is None else round(self.log_median_s * 1e3, 3)
        return {"period_ms": round(self.seconds * 1e3, 3), "source": self.source, "log_median_ms": med}

    def note(self, name: str) -> str | None:
        """A warning when the period was assumed, or when the stated one disagrees with the log."""
        if self.source == "default":
            return (f"{name}: no period in the DBC or the map and too few frames to measure one: assumed "
                    f"{self.seconds * 1e3:.0f} ms")
        med = self.log_median_s
        if med is not None and max(med / self.seconds, self.seconds / med) > MISMATCH:
            return (f"{name}: {self.source} period {self.seconds * 1e3:.1f} ms, but frames arrive every "
                    f"{med * 1e3:.1f} ms (median); set messages: {{{name}: {{period_ms: ...}}}} in the map")
        return None


def log_median_period(ts: np.ndarray) -> float | None:
    """Median inter-arrival time (s) of ascending timestamps ``ts`` (s), ignoring repeats and pauses longer than
    ``PAUSE_FACTOR`` times the median of all intervals; ``None`` with fewer than ``MIN_INTERVALS`` intervals."""
    d = np.diff(np.asarray(ts, dtype=np.float64))
    d = d[d > 0]
    if d.size < MIN_INTERVALS:
        return None
    return float(np.median(d[d <= PAUSE_FACTOR * np.median(d)]))


def message_period(msg: Message, ts: np.ndarray, override_ms: float | None) -> Period:
    """The period of ``msg`` given its frames' times ``ts`` (s, ascending) and the map's override (ms)."""
    med = log_median_period(ts)
    if override_ms:
        return Period(override_ms / 1e3, "map", med)
    if msg.cycle_time:
        return Period(cycle_time_s(msg), "dbc", med)
    if med is not None:
        return Period(med, "log", med)
    return Period(DEFAULT_PERIOD_S, "default", med)
