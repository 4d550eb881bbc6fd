"""Loading DBC files with cantools, the way real production DBCs need it (``strict=False``)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cantools
from cantools.database.can import Database, Message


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
