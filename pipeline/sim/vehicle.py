"""The test car: the paper's SUV (WEY VV5) as a planar body on four wheels, and its equations of motion.

Body: longitudinal, lateral and yaw degrees of freedom in the vehicle frame (x forward, y left, yaw counter-
clockwise); load transfer from the pitch/roll angles of a second-order suspension model, which also gives the
observed pitch and roll rates. Wheels: ``J dw/dt = -r Fx - T_brake + T_drive``, integrated implicitly in the
tyre stiffness so a 1 kHz step is stable down to standstill. The equations are scalar ``numba`` functions that
the batched kernel (``kernel.py``) calls per episode and wheel.

Paper Table "Parameters of our experimental vehicle" gives mass, wheelbase, FWD and 225/60 R18 tyres; the rest
are documented assumptions for a C-SUV of that size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pipeline.contract import G


@dataclass(frozen=True)
class VehicleParams:
    """Static vehicle parameters (SI units unless the name says otherwise)."""

    name: str = "wey_vv5"
    mass: float = 1630.0  #: curb weight (kg), paper
    wheelbase_m: float = 2.68  #: paper
    cg_to_front: float = 1.10  #: CG to front axle (m): ~59 % static front load, typical FWD SUV
    cg_height: float = 0.62  #: (m), assumption for an SUV with 170 mm clearance
    track: float = 1.58  #: track width front and rear (m), assumption (width 1857 mm)
    yaw_inertia: float = 2750.0  #: (kg m^2) ~ m a b
    rolling_radius: float = 0.350  #: 225/60 R18 unloaded 0.364 m, loaded rolling radius (m)
    wheel_inertia: tuple[float, float, float, float] = (1.4, 1.4, 1.2, 1.2)  #: incl. brake disc, front driveline
    brake_gain: tuple[float, float, float, float] = (250.0, 250.0, 100.0, 100.0)  #: caliper torque (N m/MPa)
    steering_ratio: float = 15.5  #: N_s, steering-wheel to road-wheel angle
    cornering_scale: float = 0.55  #: k_y: lateral slip stiffness relative to longitudinal
    drag_area: float = 0.95  #: Cd * A (m^2)
    rolling_resistance: float = 0.012  #: coefficient (dimensionless)
    front_roll_share: float = 0.55  #: share of lateral load transfer on the front axle
    pitch_gain: float = 0.0045  #: steady pitch per longitudinal acceleration (rad per m/s^2), nose-down +
    roll_gain: float = 0.006  #: steady roll per lateral acceleration (rad per m/s^2), right side down +
    susp_freq_hz: float = 1.5  #: body pitch/roll natural frequency
    susp_damping: float = 0.5  #: damping ratio
    engine_torque_per_n: float = 12.0  #: drive torque per accelerator pedal force (N m / N)

    @property
    def cg_to_rear(self) -> float:
        return self.wheelbase_m - self.cg_to_front

    @property
    def wheel_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """Wheel contact positions in the vehicle frame (m), wheel order fl, fr, rl, rr."""
        a, b, h = self.cg_to_front, self.cg_to_rear, self.track / 2
        return np.array([a, a, -b, -b]), np.array([h, -h, h, -h])

    @property
    def static_loads(self) -> np.ndarray:
        """Static vertical wheel loads (N)."""
        w = self.mass * G / self.wheelbase_m
        front, rear = w * self.cg_to_rear / 2, w * self.cg_to_front / 2
        return np.array([front, front, rear, rear])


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
