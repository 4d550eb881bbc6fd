"""Progress lines for the phases of a stage that show no progress bar (loading, checks, registration)."""

from __future__ import annotations

import sys


def say(stage: str, message: str) -> None:
    """One line on stderr, flushed at once: ``reinvbc <stage>: <message>``."""
    print(f"reinvbc {stage}: {message}", file=sys.stderr, flush=True)
