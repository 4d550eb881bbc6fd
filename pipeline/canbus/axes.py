"""The data contract's axis conventions, checked on a decoded log.

Axes are ISO 8855 (x forward, y left, z up): ``ax < 0`` braking, ``ay > 0`` turning left, ``yaw_rate > 0``
counter-clockwise seen from above, ``pitch_rate > 0`` nose going down, ``roll_rate > 0`` right side going down,
``steer > 0`` left. ``ax`` and ``ay`` are body-fixed accelerometer readings (gravity projected by pitch and roll
included); ``az`` is gravity-compensated, about 0 m/s^2 at rest on level ground (the simulator's
``sim/kernel.py:truth_row``). A raw accelerometer reads about +9.81 m/s^2 at rest instead (-9.81 with its z axis
down); the signal map converts with ``offset: -9.80665`` (and ``invert: true``).
"""

from __future__ import annotations

import numpy as np

from pipeline.contract import G  # standard gravity (m/s^2)

MIN_REST_SAMPLES = 10  #: grid samples at rest needed to judge az at rest; fewer: the whole log's median


def az_convention_note(cols: dict[str, np.ndarray], v_eps_kmh: float) -> str | None:
    """A warning when a mapped ``az`` (m/s^2, grid column) reads about +-g at rest (``v < v_eps_kmh``, km/h):
    the log carries a raw accelerometer; the note says what to add to the map. None when az fits or is absent."""
    az = cols.get("az")
    if az is None:
        return None
    v = cols.get("v")
    finite = np.isfinite(az)
    rest = finite & (v < v_eps_kmh) if v is not None else np.zeros_like(finite)
    where = "at rest"
    if rest.sum() < MIN_REST_SAMPLES:
        rest, where = finite, "over the log (no standstill)"
    if not rest.any():
        return None
    med = float(np.median(az[rest]))
    if abs(med) < G / 2:
        return None
    fix = "offset: -9.80665" if med > 0 else "invert: true and offset: -9.80665 (its z axis points down)"
    return (f"az reads {med:+.2f} m/s^2 {where} (median), but the contract's az is gravity-compensated (about 0 "
            f"at rest): add {fix} to the signal map's az entry")
