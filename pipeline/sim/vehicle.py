"""The test car: the paper's SUV (WEY VV5) as a planar body on four wheels, and its equations of motion.

Body: longitudinal, lateral and yaw degrees of freedom in the vehicle frame (x forward, y left, yaw counter-
clockwise); load transfer from the pitch/roll angles of a second-order suspension model, which also gives the
observed pitch and roll rates. Wheels: ``J dw/dt = -r Fx - T_brake + T_drive``, integrated implicitly in the
tyre stiffness so a 1 kHz step is stable down to standstill. The equations are scalar ``numba`` functions that
the batched kernel (``kernel.py``) calls per episode and wheel.

The car's parameters are :class:`pipeline.sim.params.VehicleParams` (re-exported here).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline.contract import G
from pipeline.sim.params import VehicleParams

__all__ = ["VehicleParams", "resistance", "suspension_step", "wheel_loads", "wheel_speed_step"]


@njit(cache=True)
def resistance(vx: float, drag_area: float, rolling_resistance: float, mass: float) -> float:
    """Aerodynamic drag plus rolling resistance on the body (N, opposing +x motion at ``vx`` m/s)."""
    return 0.5 * 1.2 * drag_area * vx * abs(vx) + rolling_resistance * mass * G * math.tanh(vx)


@njit(cache=True)
def wheel_loads(static: np.ndarray, mass: float, cg_height: float, wheelbase: float, track: float,
                front_roll_share: float, ax_eff: float, ay_eff: float, out: np.ndarray) -> None:
    """Vertical wheel loads (N) into ``out (4,)``: static loads plus quasi-static transfer of the body's
    effective accelerations (m/s², from the suspension angles), floored at 50 N."""
    dlong = mass * cg_height * ax_eff / wheelbase / 2.0  # per wheel; the front unloads when ax > 0
    dlat = mass * cg_height * ay_eff / track  # ay > 0 (left) loads the right wheels
    df, dr = dlat * front_roll_share, dlat * (1.0 - front_roll_share)
    out[0] = max(static[0] - dlong - df, 50.0)
    out[1] = max(static[1] - dlong + df, 50.0)
    out[2] = max(static[2] + dlong - dr, 50.0)
    out[3] = max(static[3] + dlong + dr, 50.0)


@njit(cache=True)
def wheel_speed_step(omega: float, torque: float, stiffness: float, v_den: float, inertia: float,
                     radius: float, dt: float) -> float:
    """Wheel angular speed (rad/s) after ``dt``: ``J dw/dt = torque(w)``, implicit in the tyre stiffness.

    ``torque = -r Fx - T_brake + T_drive`` at the current ``w``; linearising ``-r Fx(w)`` gives
    ``d torque/dw = -r^2 stiffness / v_den``, so the step is stable at any speed. Never negative: a brake
    torque larger than the tyre torque holds a stopped wheel (static pad friction).
    """
    return max(omega + dt * torque / (inertia + dt * radius * radius * stiffness / v_den), 0.0)


@njit(cache=True)
def suspension_step(angle: float, rate: float, target: float, freq_hz: float, damping: float, dt: float
                    ) -> tuple[float, float]:
    """Second-order body angle (rad) towards its steady value, semi-implicit Euler; returns (angle, rate)."""
    wn = 2.0 * math.pi * freq_hz
    rate += (wn * wn * (target - angle) - 2.0 * damping * wn * rate) * dt
    return angle + rate * dt, rate
