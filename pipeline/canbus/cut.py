"""From a log's 50 Hz grid columns to its episodes — brake applications to standstill, or the whole log as
gap-free segments — and, when none comes out, why.

``decode.segment: applications`` (default) cuts each brake application that reaches standstill (with pre- and
post-roll, see :func:`pipeline.canbus.resample.brake_applications`); an episode with an expired value in any
channel is dropped with the reason. ``decode.segment: whole`` keeps the log itself: every maximal stretch of at
least ``min_segment_s`` in which every mapped channel is fresh (for checking a logger, a map or a new car, not
for training).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from pipeline.canbus.resample import GRID_DT, Application, Presses, brake_applications, segments
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS

if TYPE_CHECKING:
    from pipeline.canbus.decode import DecodeParams

STALE_SHARE = 0.05  #: a channel missing or stale on more than this share of the grid is named in the reason


@dataclass
class Cut:
    """Episodes (application, grid columns) of one log, what was found but not kept, and why nothing was."""

    episodes: list[tuple[Application, dict[str, np.ndarray]]] = field(default_factory=list)
    found: int = 0  #: applications to standstill (or segments) found, kept or dropped
    partial: int = 0  #: brake applications that did not reach standstill
    standing: int = 0  #: presses that began at standstill (no application)
    dropped: list[str] = field(default_factory=list)
    no_episode: str | None = None


def cut_episodes(cols: dict[str, np.ndarray], prm: DecodeParams) -> Cut:
    """Episodes of the grid columns ``cols`` (channel -> (N,) values, NaN where stale) under ``prm``."""
    if prm.segment == "whole":
        valid = np.logical_and.reduce([np.isfinite(x) for x in cols.values()])
        presses = Presses(segments(valid, round(prm.min_segment_s / GRID_DT)), [], 0)
    else:
        presses = brake_applications(
            cols["f_brake"], cols["v"], on_n=prm.brake_on_n, off_n=prm.brake_off_n, v_eps_kmh=prm.v_eps_kmh,
            pre_roll=round(prm.pre_roll_s / GRID_DT), post_roll=round(prm.post_roll_s / GRID_DT))
    out = Cut(found=len(presses.applications), partial=len(presses.partial), standing=presses.standing)
    for a in presses.applications:
        sl = slice(a.start, a.end)
        nan_cols = [c for c in cols if np.isnan(cols[c][sl]).any()]
        if nan_cols:
            first = min(int(np.flatnonzero(np.isnan(cols[c][sl]))[0]) for c in nan_cols)
            out.dropped.append(f"{a.kind} at t={a.onset * GRID_DT:.2f} s: gap in {', '.join(nan_cols)} at "
                               f"t={(a.start + first) * GRID_DT:.2f} s")
            continue
        table = {"t": np.arange(a.end - a.start) * GRID_DT}
        table |= {c: cols[c][sl].astype(np.float32) for c in OBS_CHANNELS if c in cols}
        table |= {c: cols[c][sl].astype(np.int8) for c in ACTION_CHANNELS if c in cols}
        out.episodes.append((a, table))
    if not out.episodes:
        out.no_episode = no_episode_reason(cols, prm, presses)
    return out


def no_episode_reason(cols: dict[str, np.ndarray], prm: DecodeParams, presses: Presses) -> str:
    """One line: why the grid columns gave no episode (``presses``: what the cutting found), then each channel
    missing or stale on more than ``STALE_SHARE`` of the grid."""
    n = len(next(iter(cols.values()))) if cols else 0
    found, partial, standing = len(presses.applications), presses.partial, presses.standing
    if prm.segment == "whole":
        why = f"no gap-free stretch of at least {prm.min_segment_s:g} s with every mapped channel fresh"
    elif found:
        why = f"all {found} brake application(s) to standstill dropped for gaps (see warnings)"
    elif partial or standing:
        parts = []
        if partial:  # the lowest speed of the presses that did not reach standstill, not of the standing ones
            v = np.concatenate([cols["v"][a:b] for a, b in partial])
            lowest = f"{np.nanmin(v):.1f} km/h" if np.isfinite(v).any() else "unknown: v stale"
            parts.append(f"{len(partial)} brake application(s), none reached standstill (v < v_eps_kmh="
                         f"{prm.v_eps_kmh:g} km/h; lowest v while braking {lowest})")
        if standing:
            parts.append(f"{standing} press(es) began at standstill (v < v_eps_kmh={prm.v_eps_kmh:g} km/h)")
        why = "; ".join(parts)
    else:
        f = cols["f_brake"]
        top = f"{np.nanmax(f):.1f} N" if np.isfinite(f).any() else "no fresh value"
        why = (f"no brake onset: f_brake never above brake_on_n={prm.brake_on_n:g} N (max {top} over "
               f"{n * GRID_DT:.1f} s)")
    stale = [(c, float(np.isnan(x).mean())) for c, x in cols.items()]
    return "; ".join([why] + [f"{c} missing/stale on {s:.0%} of the grid" for c, s in stale if s > STALE_SHARE])
