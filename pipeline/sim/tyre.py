"""Tyre–road friction: the Burckhardt slip curve per surface, combined slip by the slip-vector rule.

Burckhardt (1993), as in Kiencke & Nielsen, *Automotive Control Systems*: ``mu(s) = c1 (1 - exp(-c2 s)) - c3 s``
for slip magnitude ``s`` in [0, 1]. It has a peak at ``s* = ln(c1 c2 / c3) / c2`` and a falling branch towards the
locked-wheel value ``mu(1)``. Combined slip: the force opposes the slip vector ``(s_x, k_y tan(alpha))`` with
magnitude ``mu(|sigma|) Fz`` (``k_y`` scales lateral stiffness to a realistic cornering stiffness).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Surface:
    """A road surface by its Burckhardt coefficients (dimensionless)."""

    name: str
    c1: float
    c2: float
    c3: float

    def mu(self, s: float | np.ndarray) -> np.ndarray:
        """Friction coefficient at slip magnitude ``s`` (dimensionless, clipped to [0, 1])."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
        return np.vectorize(lambda x: burckhardt(self.c1, self.c2, self.c3, x)[0])(s)

    @property
    def slip_peak(self) -> float:
        """Slip at the friction peak (dimensionless)."""
        if self.c3 <= 0 or self.c1 * self.c2 <= self.c3:
            return 1.0
        return min(1.0, math.log(self.c1 * self.c2 / self.c3) / self.c2)

    @property
    def mu_peak(self) -> float:
        """Peak friction coefficient: the friction limit an ideal ABS could use."""
        return float(self.mu(self.slip_peak))

    @property
    def mu_locked(self) -> float:
        """Friction coefficient of a locked, sliding wheel (slip 1)."""
        return float(self.mu(1.0))


# Literature coefficients (Burckhardt 1993; Kiencke & Nielsen 2005, Table 7.2) and two low-friction surfaces of
# ours fitted to the paper's test track: oil-coated basalt/plastic sheets (mu_peak ~0.4) and a smooth ice
# (mu_peak ~0.1) like CarSim's.
SURFACES: dict[str, Surface] = {
    s.name: s
    for s in (
        Surface("dry_asphalt", 1.2801, 23.99, 0.52),
        Surface("dry_concrete", 1.1973, 25.168, 0.5373),
        Surface("wet_asphalt", 0.857, 33.822, 0.347),
        Surface("wet_cobblestone", 0.4004, 33.708, 0.1204),
        Surface("wet_basalt", 0.46, 38.0, 0.14),
        Surface("snow", 0.1946, 94.129, 0.0646),
        Surface("ice", 0.115, 140.0, 0.03),
    )
}


def surface(name: str) -> Surface:
    """Look a surface up by name, with a clear error listing the known ones."""
    try:
        return SURFACES[name]
    except KeyError:
        raise KeyError(f"unknown surface {name!r}; known: {', '.join(SURFACES)}") from None


@njit(cache=True)
def burckhardt(c1: float, c2: float, c3: float, s: float) -> tuple[float, float]:
    """``mu(s)`` and ``dmu/ds`` of the Burckhardt curve at slip magnitude ``s`` >= 0 (clipped to 1)."""
    s = min(s, 1.0)
    e = math.exp(-c2 * s)
    return c1 * (1.0 - e) - c3 * s, c1 * c2 * e - c3


@njit(cache=True)
def tyre_forces(c1: float, c2: float, c3: float, fz: float, sx: float, tan_alpha: float, k_y: float
                ) -> tuple[float, float, float]:
    """Tyre forces in the wheel frame from longitudinal slip ``sx`` and lateral slip ``tan_alpha``.

    Returns ``(fx, fy, stiffness)``: forces in N (``fx`` < 0 decelerates when ``sx`` > 0, ``fy`` opposes
    lateral sliding) and the non-negative ``-dfx/dsx`` (N) that the implicit wheel update uses.
    """
    sy = k_y * tan_alpha
    sig = math.sqrt(sx * sx + sy * sy) + 1e-9
    mu, dmu = burckhardt(c1, c2, c3, sig)
    mu_over = mu / sig
    ux, uy = sx / sig, sy / sig
    stiffness = fz * (max(dmu, 0.0) * ux * ux + mu_over * uy * uy)
    return -fz * mu_over * sx, -fz * mu_over * sy, stiffness
