"""Road: friction per wheel from a surface layout along the path (straight or constant-radius curve).

A layout is a list of segments along the centre line, each with a left and a right surface: one segment with
the same surface is a uniform road, different left/right surfaces a split-friction road, two segments a
friction jump at a station. Positions are global metres; the centre line starts at the origin heading +x and
turns left for a positive curvature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pipeline.contract import G
from pipeline.sim.tyre import surface


@dataclass(frozen=True)
class Segment:
    """From ``start_m`` (station along the centre line, m) on: surfaces left and right of the centre line."""

    start_m: float
    left: str
    right: str


@dataclass(frozen=True)
class RoadLayout:
    """Segments (sorted by start) and the centre line's curvature (1/m, positive = left turn)."""

    segments: tuple[Segment, ...]
    curvature: float = 0.0

    def __post_init__(self) -> None:
        if not self.segments or self.segments[0].start_m > -1e6:
            # The first segment always covers everything before it.
            first = self.segments[0] if self.segments else Segment(0.0, "dry_asphalt", "dry_asphalt")
            object.__setattr__(self, "segments", (Segment(-1e9, first.left, first.right), *self.segments[1:]))
        starts = [s.start_m for s in self.segments]
        if starts != sorted(starts):
            raise ValueError(f"road segments must be sorted by start_m, got {starts}")
        for seg in self.segments:
            surface(seg.left), surface(seg.right)  # fail early on an unknown name

    def mu_peak_at(self, station_m: float) -> float:
        """Mean peak friction of the left and right surface at a station (dimensionless)."""
        seg = [s for s in self.segments if s.start_m <= station_m][-1]
        return 0.5 * (surface(seg.left).mu_peak + surface(seg.right).mu_peak)

    def ideal_stopping_distance(self, v0_ms: float, start_station_m: float, mu_scale: float = 1.0) -> float:
        """Friction-limit stopping distance (m) from ``v0_ms`` (m/s) at a station: every wheel at its peak.

        Integrates ``d(v^2) = -2 g mu_peak ds`` through the segments (split roads use the left/right mean).
        """
        v2, s = v0_ms**2, start_station_m
        bounds = [seg.start_m for seg in self.segments[1:] if seg.start_m > s] + [np.inf]
        for end in bounds:
            decel2 = 2.0 * G * mu_scale * self.mu_peak_at(s)
            if v2 <= decel2 * (end - s):
                return s + v2 / decel2 - start_station_m
            v2 -= decel2 * (end - s)
            s = end
        raise AssertionError("unreachable")


MAX_SEGMENTS = 4  #: padding of the segment arrays, so batches with different layouts can swap rows


class RoadBatch:
    """A batch of layouts as padded arrays (``starts (B, K)``, ``coef (B, K, 2, 3)``) for the physics kernel."""

    def __init__(self, layouts: list[RoadLayout], mu_scale: np.ndarray, n_segments: int = MAX_SEGMENTS) -> None:
        k = max(n_segments, *(len(lay.segments) for lay in layouts))
        b = len(layouts)
        self.starts = np.full((b, k), np.inf)
        self.coef = np.zeros((b, k, 2, 3))  # [..., side (0 left, 1 right), c1..c3]
        for i, lay in enumerate(layouts):
            for j, seg in enumerate(lay.segments):
                self.starts[i, j] = seg.start_m
                for side, name in enumerate((seg.left, seg.right)):
                    sf = surface(name)
                    self.coef[i, j, side] = (sf.c1 * mu_scale[i], sf.c2, sf.c3 * mu_scale[i])
        self.curvature = np.array([lay.curvature for lay in layouts])


@njit(cache=True)
def station_offset(x: float, y: float, curvature: float) -> tuple[float, float]:
    """Station along and signed offset from the centre line (m, left positive) of a global point (m)."""
    if abs(curvature) < 1e-9:
        return x, y
    sgn = -1.0 if curvature < 0 else 1.0
    radius = 1.0 / abs(curvature)
    ym = sgn * y
    return radius * math.atan2(x, radius - ym), sgn * (radius - math.hypot(x, ym - radius))


@njit(cache=True)
def friction_coefficients(starts: np.ndarray, coef: np.ndarray, curvature: float, x: float, y: float
                          ) -> tuple[float, float, float]:
    """Burckhardt ``(c1, c2, c3)`` under a global point, from one episode's ``starts (K,)``, ``coef (K, 2, 3)``."""
    s, d = station_offset(x, y, curvature)
    seg = 0
    for j in range(1, starts.shape[0]):
        if s >= starts[j]:
            seg = j
    side = 1 if d < 0 else 0
    return coef[seg, side, 0], coef[seg, side, 1], coef[seg, side, 2]
