"""Brake hydraulics: master cylinder from pedal force and the HCU's four valve modes per wheel.

Flow through a valve orifice is turbulent, ``q ~ sqrt(dp)``; we use ``k dp / sqrt(|dp| + p0)`` (MPa/s), which
is the same for large ``dp`` and smooth at zero so an explicit 1 kHz update never overshoots its target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit


@dataclass(frozen=True)
class HydraulicsParams:
    """Hydraulic control unit (HCU) and master cylinder. Pressures in MPa, flow gains in MPa/s per sqrt(MPa)."""

    mc_gain: float = 0.04  #: master-cylinder pressure per pedal force (MPa/N), booster included
    mc_preload: float = 20.0  #: pedal force before pressure builds (N)
    mc_max: float = 20.0  #: booster run-out pressure (MPa)
    mc_tau: float = 0.02  #: master-cylinder build lag (s)
    k_normal: float = 60.0  #: switching valve in normal mode (code 3): big bidirectional orifice
    k_increase: float = 6.0  #: inlet valve open in braking mode (code 1): build towards master only
    k_decrease: float = 25.0  #: outlet valve open (code 2): dump to the low-pressure accumulator
    rear_factor: float = 1.3  #: rear calipers have less volume: same orifice, faster pressure change
    p0: float = 0.05  #: orifice regularisation (MPa)
    valve_delay: float = 0.004  #: valve switching delay (s)


@njit(cache=True)
def master_pressure_target(f_brake: float, gain: float, preload: float, p_max: float) -> float:
    """Static master-cylinder pressure (MPa) for a pedal force (N)."""
    return min(max(gain * (f_brake - preload), 0.0), p_max)


@njit(cache=True)
def orifice_flow(k: float, dp: float, p0: float) -> float:
    """Pressure rate (MPa/s) through an orifice of gain ``k`` under a pressure difference ``dp`` (MPa)."""
    return k * dp / math.sqrt(abs(dp) + p0)


@njit(cache=True)
def pressure_step(p: float, pm: float, mode: int, k_normal: float, k_increase: float, k_decrease: float,
                  p0: float, dt: float) -> float:
    """Wheel-cylinder pressure (MPa) after ``dt`` s in valve ``mode`` (contract code) with master ``pm``.

    Invariants: the result is >= 0; increase mode never rises above ``pm``; normal mode moves towards ``pm``
    without crossing it; hold keeps ``p``.
    """
    if mode == 3:  # no control: follows the master cylinder both ways
        new = p + dt * orifice_flow(k_normal, pm - p, p0)
        if (new - pm) * (p - pm) < 0.0:
            new = pm
    elif mode == 1:  # increase: inlet open towards the master only
        new = p + dt * max(orifice_flow(k_increase, pm - p, p0), 0.0)
        if p <= pm < new:
            new = pm
    elif mode == 2:  # decrease: outlet open to the accumulator
        new = p - dt * orifice_flow(k_decrease, p, p0)
    else:  # hold
        new = p
    return max(new, 0.0)
