"""The data-quality gate: per-log findings, and the verdict accepted / warnings / quarantined.

Findings are counted per message and channel with the position (frame index and time) of the first
occurrence. Thresholds (``QualityLimits``) decide what quarantines a log; everything else found becomes a
warning. A quarantined log never produces Parquet.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pipeline.schema import param

ACCEPTED, WARNINGS, QUARANTINED = "accepted", "accepted_with_warnings", "quarantined"


@dataclass(frozen=True)
class QualityLimits:
    """Rates above which a finding quarantines the log (share of that message's frames or channel's samples)."""

    max_checksum_error_rate: float = param(0.02, ge=0.0, le=1.0)
    max_counter_error_rate: float = param(0.05, ge=0.0, le=1.0)
    max_dlc_error_rate: float = param(0.02, ge=0.0, le=1.0)
    max_out_of_range_rate: float = param(0.01, ge=0.0, le=1.0)
    max_backwards_s: float = param(0.001, ge=0.0)  #: s timestamps may step back (merged channels)
    max_gap_periods: int = param(3, ge=1)  #: a message missing for longer than this many periods is a gap
    #: error frames (or remote frames) above this share of all frames read give a warning (never quarantine)
    warn_error_frame_rate: float = param(0.01, ge=0.0, le=1.0)


@dataclass
class Finding:
    """One kind of problem in one message or channel."""

    kind: str
    where: str
    count: int
    total: int
    first_frame: int | None = None
    first_time: float | None = None

    @property
    def rate(self) -> float:
        return self.count / self.total if self.total else 1.0

    def text(self) -> str:
        pos = f", first at frame {self.first_frame}" if self.first_frame is not None else ""
        pos += f" (t={self.first_time:.3f} s)" if self.first_time is not None else ""
        return f"{self.kind} in {self.where}: {self.count}/{self.total}{pos}"


@dataclass
class QualityReport:
    """Everything the gate found in one log, and its verdict."""

    file: str
    findings: list[Finding] = field(default_factory=list)
    fatal: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    periods: dict[str, dict[str, Any]] = field(default_factory=dict)  #: message -> ``Period.as_dict()``
    no_episode: str | None = None  #: why a usable log gave no episode
    incomplete: list[str] = field(default_factory=list)  #: why frames are missing (cut, unfinalised): warnings

    def add(self, f: Finding, limit: float | None) -> None:
        if f.count == 0:
            return
        if limit is not None and f.rate > limit:
            self.fatal.append(f"{f.text()} exceeds {limit:.1%}")
        else:
            self.findings.append(f)

    @property
    def status(self) -> str:
        if self.fatal:
            return QUARANTINED
        return WARNINGS if self.findings or self.notes or self.incomplete else ACCEPTED

    def as_dict(self) -> dict[str, Any]:
        return {"file": self.file, "status": self.status, "reasons": list(self.fatal),
                "warnings": list(self.incomplete) + [f.text() for f in self.findings] + list(self.notes),
                "counts": dict(self.counts), "no_episode": self.no_episode, "periods": dict(self.periods),
                "incomplete": list(self.incomplete)}
