"""The promotion decision for an evaluated policy: safety gates first, then the score against the champion.

Gates (every required scenario, worst repetition): no wheel lock-up and deviation <= ``max_deviation_deg``.
Score: mean stopping efficiency over the required scenarios (mean over repetitions per scenario; 1.0 = the
friction limit). A candidate is promoted only when every gate passes and its score is not below the current
champion's. The decision fails closed: a scenario that was not evaluated, or a metric that is missing or not a
number, is a reason not to promote.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

REQUIRED_METRICS = ("lockup", "deviation_deg", "stopping_efficiency")


@dataclass(frozen=True)
class Gates:
    max_deviation_deg: float = 1.5  #: deg, worst repetition of every scenario


@dataclass(frozen=True)
class Decision:
    promote: bool
    score: float  #: mean stopping efficiency (NaN when it cannot be computed)
    reasons: tuple[str, ...]  #: why not (empty when promoted)

    def summary(self) -> str:
        head = f"score {self.score:.3f}: " + ("promote" if self.promote else "do not promote")
        return head + "".join(f"\n- {r}" for r in self.reasons)


def _valid(x: object) -> bool:
    """A real number (bools and numpy scalars included), not NaN; ``None`` and strings are not."""
    if x is None or isinstance(x, str | bytes):
        return False
    try:
        return not math.isnan(float(x))
    except (TypeError, ValueError):
        return False


def score(results: Mapping[str, Sequence[Mapping[str, float]]], required: Sequence[str]) -> float:
    """Mean over ``required`` scenarios of the mean stopping efficiency of their repetitions; NaN if any is
    missing or invalid."""
    per = []
    for sc in required:
        reps = results.get(sc) or []
        vals = [r.get("stopping_efficiency") for r in reps]
        if not vals or not all(_valid(v) for v in vals):
            return math.nan
        per.append(sum(vals) / len(vals))
    return sum(per) / len(per) if per else math.nan


def decide(candidate: Mapping[str, Sequence[Mapping[str, float]]], required: Sequence[str],
           champion_score: float | None = None, gates: Gates = Gates(), score_on: Sequence[str] | None = None
           ) -> Decision:
    """Whether ``candidate`` (scenario -> per-repetition metrics) may become champion, and why not. The gates
    apply to every ``required`` scenario; the score is taken over ``score_on`` (default: ``required``)."""
    reasons: list[str] = []
    if not required:
        reasons.append("no scenarios required: nothing to judge")
    for sc in required:
        reps = candidate.get(sc) or []
        if not reps:
            reasons.append(f"{sc}: not evaluated")
            continue
        bad = sorted({k for r in reps for k in REQUIRED_METRICS if not _valid(r.get(k))})
        if bad:
            reasons.append(f"{sc}: metrics missing or not a number: {', '.join(bad)}")
            continue
        locked = [r for r in reps if r["lockup"]]
        if locked:
            worst = max(r.get("lock_time_s", math.nan) for r in locked)
            reasons.append(f"{sc}: wheel lock-up in {len(locked)} of {len(reps)} runs (up to {worst:.2f} s)")
        dev = max(r["deviation_deg"] for r in reps)
        if dev > gates.max_deviation_deg:
            reasons.append(f"{sc}: deviation {dev:.2f} deg > {gates.max_deviation_deg} deg")
    s = score(candidate, required if score_on is None else score_on)
    if not reasons and champion_score is not None:
        if not _valid(champion_score):
            reasons.append("the champion's score is not a number")
        elif s < champion_score:
            reasons.append(f"score {s:.3f} below the champion's {champion_score:.3f}")
    return Decision(not reasons, s, tuple(reasons))
