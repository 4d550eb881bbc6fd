"""Loading DBC files with cantools, the way real production DBCs need it (``strict=False``)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cantools
import numpy as np
from cantools.database.can import Database, Message, Signal


def load_dbc(path: str | Path) -> Database:
    """Load a DBC (non-strict: production DBCs have overlapping multiplexed signals). Clear errors on bad input."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"DBC file not found: {path}")
    try:
        return cantools.database.load_file(str(path), database_format="dbc", strict=False)
    except Exception as exc:  # cantools raises several parser error types
        raise ValueError(f"cannot parse DBC {path}: {exc}") from exc


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (provenance of DBCs and logs)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def cycle_time_s(message: Message, default_s: float | None = None) -> float:
    """A message's send period (s) from the DBC's ``GenMsgCycleTime`` attribute."""
    if message.cycle_time:
        return message.cycle_time / 1000.0
    if default_s is None:
        raise ValueError(f"message {message.name} has no GenMsgCycleTime in the DBC")
    return default_s


def physical_range(signal: Signal) -> tuple[float, float]:
    """The range an ECU saturates a signal's physical value to: the DBC's ``[min|max]``, or the range the field
    can represent where the DBC gives none or one the field cannot hold (some production DBCs write raw counts
    there, e.g. Toyota's KINEMATICS ``[0|65535]`` on 10-bit fields)."""
    if signal.is_float:
        return (signal.minimum if signal.minimum is not None else -np.inf,
                signal.maximum if signal.maximum is not None else np.inf)
    n = signal.length
    raw = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if signal.is_signed else (0, (1 << n) - 1)
    lo, hi = sorted(r * signal.scale + signal.offset for r in raw)
    if signal.minimum is None or signal.maximum is None or signal.minimum < lo - 1e-9 or signal.maximum > hi + 1e-9:
        return lo, hi
    return signal.minimum, signal.maximum
