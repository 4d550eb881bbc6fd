"""The car's data sheet: what a braking engineer knows of the car before any log is recorded (its mass and
geometry, the wheels' inertia, the calipers' torque per pressure, its drag and rolling resistance), turned into
the physics graph's gains (``physics.py``), which are then known, not fitted.

Fitted from logs alone these gains trade off against the tyre curve: a softer tyre with a lighter wheel explains
the same wheel speeds (``bench/RESULTS.md``, "The car's data sheet in the physics graph"). With the sheet the
logs must tell only what no sheet gives: the tyre's force-slip curve and friction level, the hydraulics' rates,
the body's pitch, the sensors' lags.

Per axle, with ``m`` the mass (kg), ``r`` the rolling radius (m), ``J`` one wheel's inertia (kg m²), ``k_b`` one
caliper's torque gain (N m/MPa), ``L`` the wheelbase, ``a`` the centre of gravity's distance to the front axle and
``h`` its height (m):

- tyre-to-wheel gain ``K = r² m g / J`` (m/s² of wheel-speed change per unit of the normalised tyre force);
- brake gain ``B = r k_b / J`` (m/s² per MPa);
- the front axle's static share of the weight ``(L - a) / L`` and its transfer ``h / L`` per g of deceleration;
- rolling resistance ``c_0 = c_rr g`` (m/s²) and drag ``c_2 = rho C_d A / (2 m)`` (1/m), rho = 1.2 kg/m³;
- for the body in the plane (``planar.py``): the axles' positions ``a`` and ``a - L`` (m), half the track, the
  yaw gain ``m g / I_z`` (1/(m s²)), the steering ratio, the roll's load transfer ``h / track`` per g of lateral
  acceleration and the front axle's share of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields

from pipeline.contract import G

RHO_AIR = 1.2  #: kg/m³
#: ``DataSheet.gains``: the longitudinal gains, then the plane's geometry (``planar.py``)
KEYS = ("k_front", "k_rear", "b_front", "b_rear", "front_share", "transfer", "c0", "c2",
        "x_front", "x_rear", "half_track", "yaw_gain", "steering_ratio", "roll_transfer", "roll_front")
LONGITUDINAL = 8  #: ``KEYS[:LONGITUDINAL]`` are the longitudinal gains, the rest the plane's geometry


@dataclass(frozen=True)
class DataSheet:
    """A car's data sheet (SI units; per-axle pairs are front, rear and describe one wheel of that axle)."""

    mass_kg: float
    wheelbase_m: float
    cg_to_front_m: float
    cg_height_m: float
    rolling_radius_m: float
    wheel_inertia_kgm2: tuple[float, float]
    brake_gain_nm_per_mpa: tuple[float, float]
    drag_area_m2: float
    rolling_resistance: float
    track_m: float
    yaw_inertia_kgm2: float
    steering_ratio: float
    front_roll_share: float  #: the front axle's share of the lateral load transfer (0-1)

    @classmethod
    def from_mapping(cls, d: Mapping) -> DataSheet:
        """A sheet from ``params.yaml``'s ``dynamics.car``; a missing, unknown or non-positive entry is a one-line
        ``ValueError`` naming it."""
        names = [f.name for f in fields(cls)]
        unknown, missing = sorted(set(d) - set(names)), [n for n in names if n not in d]
        if unknown or missing:
            what = "; ".join(f"{k} {', '.join(v)}" for k, v in (("unknown", unknown), ("missing", missing)) if v)
            raise ValueError(f"dynamics.car: {what} (it takes {', '.join(names)})")
        vals = {}
        for n in names:
            pair = n in ("wheel_inertia_kgm2", "brake_gain_nm_per_mpa")
            v = d[n]
            try:
                if isinstance(v, bool) or (pair and any(isinstance(x, bool) for x in v)):
                    raise TypeError
                v = tuple(float(x) for x in v) if pair else float(v)
            except (TypeError, ValueError):
                raise ValueError(f"dynamics.car.{n}: {v!r} is not {'a [front, rear] pair' if pair else 'a number'}"
                                 ) from None
            if pair and len(v) != 2:
                raise ValueError(f"dynamics.car.{n}: {d[n]!r} is not a [front, rear] pair")
            low = min(v if pair else (v,))
            if low < 0 or (low == 0 and n not in ("drag_area_m2", "rolling_resistance", "front_roll_share")):
                raise ValueError(f"dynamics.car.{n}: {d[n]!r} must be positive")
            vals[n] = v
        if not 0 <= vals["front_roll_share"] <= 1:
            raise ValueError("dynamics.car.front_roll_share must lie in [0, 1]")
        if not 0 < vals["cg_to_front_m"] < vals["wheelbase_m"]:
            raise ValueError("dynamics.car.cg_to_front_m must lie between the axles (0 < a < wheelbase_m)")
        return cls(**vals)

    def gains(self) -> tuple[float, ...]:
        """The physics graph's known gains, in the order of ``KEYS``."""
        r, m, (jf, jr), (kf, kr) = (self.rolling_radius_m, self.mass_kg, self.wheel_inertia_kgm2,
                                    self.brake_gain_nm_per_mpa)
        return (r * r * m * G / jf, r * r * m * G / jr, r * kf / jf, r * kr / jr,
                (self.wheelbase_m - self.cg_to_front_m) / self.wheelbase_m, self.cg_height_m / self.wheelbase_m,
                self.rolling_resistance * G, RHO_AIR * self.drag_area_m2 / (2.0 * m),
                self.cg_to_front_m, self.cg_to_front_m - self.wheelbase_m, self.track_m / 2.0,
                m * G / self.yaw_inertia_kgm2, self.steering_ratio, self.cg_height_m / self.track_m,
                self.front_roll_share)
