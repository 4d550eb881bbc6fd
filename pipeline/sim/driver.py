"""Driver model: emergency pedal application and a held steering wheel.

Before brake onset the driver holds the speed with the accelerator, lifts off shortly before braking, then
ramps the brake pedal to its target force (an emergency stop reaches it in about 0.2 s). The steering wheel is
held still: straight, or at the angle that tracks the curve's radius at the start.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.sim.vehicle import VehicleParams, resistance

LIFT_OFF_S = 0.10  #: accelerator release duration (s)
LIFT_OFF_LEAD_S = 0.15  #: release ends this long before brake onset (s)


def steering_for_curvature(p: VehicleParams, curvature: np.ndarray) -> np.ndarray:
    """Steering-wheel angle (rad, + left) that follows a curvature (1/m) kinematically."""
    return p.steering_ratio * np.arctan(p.wheelbase_m * curvature)


def cruise_pedal(p: VehicleParams, v0: np.ndarray) -> np.ndarray:
    """Accelerator pedal force (N) that balances driving resistance at ``v0`` (m/s)."""
    res = np.array([resistance(v, p.drag_area, p.rolling_resistance, p.mass) for v in np.atleast_1d(v0)])
    return res * p.rolling_radius / p.engine_torque_per_n


@njit(cache=True)
def pedal_forces(t: float, t_brake: float, f_target: float, ramp: float, f_cruise: float) -> tuple[float, float]:
    """Brake and accelerator pedal forces (N) at time ``t`` (s)."""
    rise = min(max((t - t_brake) / ramp, 0.0), 1.0)
    lift = min(max((t_brake - LIFT_OFF_LEAD_S - t) / LIFT_OFF_S, 0.0), 1.0)
    return f_target * rise * rise * (3.0 - 2.0 * rise), f_cruise * lift  # smoothstep brake ramp
