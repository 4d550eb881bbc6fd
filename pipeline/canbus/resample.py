"""Causal resampling onto the 50 Hz grid, and segmentation into brake applications or gap-free segments.

Policy (the controller sees only the past):

- an observation channel's value at grid time ``t_k`` is its latest valid sample at or before ``t_k``
  (zero-order hold, never interpolated from the future);
- a control channel's value at ``t_k`` is the command of the valve command frame the instant belongs to: the grid
  is placed ``decode.grid_offset_ms`` after the command frames (``decode.py``), so that a row holds the command
  and the samples it was decided from. A controller reads its sensors when it decides, and the bus carries those
  samples in frames sent up to a sample period after the command frame: an instant just before the command frame
  (offset -1 ms) holds samples 10 ms older than the decision's, and a code then seems to act most of a step late
  (the fitted valve delay 18 ms of 20, and a model in closed loop a step slower than the car; ``bench/RESULTS.md``);
- gaps: a held value expires after 3 periods of its message; past that the grid holds NaN and an episode that
  contains NaN is dropped with the reason recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

GRID_DT = 0.02
MAX_HOLD_PERIODS = 3


def grid(t_start: float, t_end: float, dt: float = GRID_DT) -> np.ndarray:
    """Grid times (s) from ``t_start`` up to ``t_end`` inclusive."""
    n = int(np.floor((t_end - t_start) / dt + 1e-9)) + 1
    return t_start + dt * np.arange(max(n, 0))


def hold(ts: np.ndarray, values: np.ndarray, at: np.ndarray, max_age: float, before: bool = False) -> np.ndarray:
    """Latest sample at or before each time in ``at`` (strictly before when ``before``); NaN when none is
    younger than ``max_age``. ``ts`` ascending."""
    idx = np.searchsorted(ts, at, side="left" if before else "right") - 1
    ok = idx >= 0
    out = np.full(len(at), np.nan)
    j = idx[ok]
    fresh = (at[ok] - ts[j]) <= max_age + 1e-9
    vals = np.where(fresh, values[j], np.nan)
    out[ok] = vals
    return out


@dataclass(frozen=True)
class Application:
    """One episode on the grid (indices): rows ``start:end``, with ``start <= onset <= stop < end``.

    ``kind`` ``application``: a brake application (onset: brake on, stop: standstill); ``segment``: a gap-free
    stretch of a whole log (onset = start, stop = end - 1). The pre-roll ``start:onset`` may hold an earlier
    press (a tap released before the onset, a bouncing switch): measure a stop from ``onset``, not from the
    first ``f_brake`` above the threshold."""

    start: int
    onset: int
    stop: int
    end: int
    kind: str = "application"


class Presses(NamedTuple):
    """What :func:`brake_applications` found in a brake signal (grid indices)."""

    applications: list[Application]  #: presses that braked the car to standstill, with pre- and post-roll
    partial: list[tuple[int, int]]  #: ``(onset, release)`` of presses that did not reach standstill
    standing: int  #: presses that began at standstill (``v < v_eps_kmh``): no braking run, neither of the above


def brake_applications(f_brake: np.ndarray, v: np.ndarray, *, on_n: float = 30.0, off_n: float = 15.0,
                       v_eps_kmh: float = 1.0, pre_roll: int = 25, post_roll: int = 10) -> Presses:
    """Brake applications that end at standstill, each with up to ``pre_roll`` samples before onset and
    ``post_roll`` after the stop; the presses that did not reach standstill, and the number that began at it.

    Onset: ``f_brake`` rises above ``on_n`` (N); release: it falls below ``off_n``; stop: the first sample after
    onset with ``v < v_eps_kmh`` (km/h) while still braking. The next onset is searched after the episode's end
    and after the release of any press that began inside it, so episodes never overlap and ``start <= onset``
    (a flickering brake switch). A press that begins at standstill (parked, creeping to a halt and pressing
    again) is no application: it is only counted (``standing``).
    """
    fb = np.nan_to_num(f_brake, nan=0.0)
    apps, partial, standing = [], [], 0
    k, n, prev_end = 0, len(fb), 0
    while k < n:
        on = np.flatnonzero(fb[k:] > on_n)
        if not on.size:
            break
        onset = k + int(on[0])
        off = np.flatnonzero(fb[onset:] < off_n)
        release = onset + int(off[0]) if off.size else n
        still = np.flatnonzero(np.nan_to_num(v[onset:release], nan=np.inf) < v_eps_kmh)
        if still.size and still[0] == 0:  # pressed while standing (a re-press, creeping): no braking run
            standing += 1
            k = release + 1
            continue
        if still.size:
            stop = onset + int(still[0])
            start = max(onset - pre_roll, prev_end)
            end = min(stop + post_roll + 1, n)
            apps.append(Application(start, onset, stop, end))
            prev_end = end
            k = _past_represses(fb, release + 1, end, on_n, off_n)
        else:
            partial.append((onset, release))
            k = release + 1
    return Presses(apps, partial, standing)


def _past_represses(fb: np.ndarray, k: int, end: int, on_n: float, off_n: float) -> int:
    """Where to search for the next onset after an application released at ``k - 1`` and cut up to ``end``:
    presses that begin inside the episode (a flickering switch) belong to it, up to their own release."""
    while k < end:
        on = np.flatnonzero(fb[k:end] > on_n)
        if not on.size:
            break
        off = np.flatnonzero(fb[k + int(on[0]):] < off_n)
        k = k + int(on[0]) + int(off[0]) + 1 if off.size else len(fb)
    return max(k, end)


def segments(valid: np.ndarray, min_len: int) -> list[Application]:
    """Maximal runs of ``valid`` grid steps (every channel fresh) at least ``min_len`` steps long, as
    ``kind="segment"`` episodes."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], valid.astype(np.int8), [0]])))
    return [Application(int(a), int(a), int(b) - 1, int(b), "segment")
            for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= max(min_len, 1)]
