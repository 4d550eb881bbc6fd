"""The test car's static parameters: the paper's SUV (WEY VV5).

Paper Table "Parameters of our experimental vehicle" gives mass, wheelbase, FWD and 225/60 R18 tyres; the rest
are documented assumptions for a C-SUV of that size. Numba-free, so that the braking report can read the car's
geometry without loading the equations of motion (``pipeline.sim.vehicle``, which re-exports the class).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

    def data_sheet(self) -> dict[str, float | list[float]]:
        """The car's data sheet as ``params.yaml``'s ``dynamics.car`` takes it (``pipeline/dynamics/datasheet.py``):
        what its maker would tell a braking engineer, one wheel per axle (front, rear)."""
        return {"mass_kg": self.mass, "wheelbase_m": self.wheelbase_m, "cg_to_front_m": self.cg_to_front,
                "cg_height_m": self.cg_height, "rolling_radius_m": self.rolling_radius,
                "wheel_inertia_kgm2": [self.wheel_inertia[0], self.wheel_inertia[2]],
                "brake_gain_nm_per_mpa": [self.brake_gain[0], self.brake_gain[2]],
                "drag_area_m2": self.drag_area, "rolling_resistance": self.rolling_resistance,
                "track_m": self.track, "yaw_inertia_kgm2": self.yaw_inertia, "steering_ratio": self.steering_ratio,
                "front_roll_share": self.front_roll_share}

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
