"""Braking metrics of the data contract, on one run's time series (pure functions, any uniform sample rate).

- braking distance (m): from brake onset (the caller's onset index, else the first sample with ``f_brake`` over
  a threshold) until ``v < v_eps``;
- deviation (deg): |heading at stop − expected heading|, headings integrated from ``yaw_rate`` and from the
  kinematic ``yaw_rate_exp`` of the steering; plus peak |yaw_rate − yaw_rate_exp| and lateral offset (m);
- wheel lock-up: a wheel with ``eta > 0.9`` for longer than 0.1 s while ``v > 10 km/h``; total lock time (s) of
  the logged wheels;
- stopping efficiency: ideal (friction-limit) distance / distance.

A car that logs no yaw rate, steering or some wheel speed still gets the metrics its channels feed: the others
are NaN (``lockup`` None), and :func:`not_computed` names them with the missing channels.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import asdict, dataclass

import numpy as np

from pipeline.contract import KMH_PER_MS, WHEEL_SPEED_CHANNELS, expected_yaw_rate, slip_ratio

BRAKE_ONSET_N = 30.0  #: pedal force that marks brake onset (N)
LOCK_SLIP = 0.9
LOCK_MIN_S = 0.1
LOCK_MIN_SPEED_KMH = 10.0
_YAW_INPUTS = ("yaw_rate", "steer")
METRIC_INPUTS: dict[str, tuple[str, ...]] = {
    "deviation_deg": _YAW_INPUTS, "peak_yaw_error": _YAW_INPUTS, "lateral_offset_m": _YAW_INPUTS,
    "lockup": WHEEL_SPEED_CHANNELS, "lock_time_s": WHEEL_SPEED_CHANNELS, "lock_time_per_wheel_s": WHEEL_SPEED_CHANNELS,
}
"""The optional input channels of each metric (``v`` and ``f_brake`` feed all of them)."""


@dataclass(frozen=True)
class BrakingMetrics:
    """What a braking engineer reads off one stop."""

    stopped: bool  #: v fell below v_eps within the record
    v0_kmh: float  #: speed at brake onset
    distance_m: float
    stop_time_s: float  #: from brake onset
    deviation_deg: float
    peak_yaw_error: float  #: rad/s
    lateral_offset_m: float
    lockup: bool | None  #: None: no present wheel locked, but a wheel speed is missing
    #: s, summed over the logged wheels (an unlogged wheel adds nothing; NaN when no wheel is logged), counting
    #: only lock episodes longer than LOCK_MIN_S
    lock_time_s: float
    lock_time_per_wheel_s: tuple[float, float, float, float]  #: NaN for a missing wheel
    stopping_efficiency: float  #: NaN when the ideal distance is unknown

    def as_dict(self) -> dict:
        return asdict(self)


def _cumtrapz(y: np.ndarray, dt: float) -> np.ndarray:
    out = np.zeros_like(y, dtype=np.float64)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1])) * dt
    return out


def lock_times(v_kmh: np.ndarray, w_kmh: np.ndarray, dt: float, v_eps_kmh: float = 1.0) -> np.ndarray:
    """Per wheel, the total time (s) spent in lock episodes longer than ``LOCK_MIN_S`` above 10 km/h."""
    locked = (slip_ratio(v_kmh, w_kmh, v_eps_kmh) > LOCK_SLIP) & (np.asarray(v_kmh)[:, None] > LOCK_MIN_SPEED_KMH)
    out = np.zeros(locked.shape[1])
    for i in range(locked.shape[1]):
        edges = np.diff(np.concatenate([[0], locked[:, i].astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        runs = (ends - starts) * dt
        out[i] = runs[runs > LOCK_MIN_S + 1e-9].sum()
    return out


def braking_metrics(t: np.ndarray, v_kmh: np.ndarray, yaw_rate: np.ndarray | None, steer: np.ndarray | None,
                    f_brake: np.ndarray, w_kmh: np.ndarray | None, *, steering_ratio: float, wheelbase_m: float,
                    ideal_distance_m: float = float("nan"), v_eps_kmh: float = 1.0,
                    on_n: float = BRAKE_ONSET_N, onset_index: int | None = None) -> BrakingMetrics:
    """Metrics of one stop from uniformly sampled channels (contract units: s, km/h, rad/s, rad, N).

    ``w_kmh`` has shape ``(T, 4)`` (a column of NaN: that wheel is not logged). Brake onset is the sample
    ``onset_index`` when given (a decoded episode's own onset: its pre-roll may hold an earlier tap of the pedal
    or a bouncing switch), else the first sample with ``f_brake`` above ``on_n`` (N).
    ``yaw_rate``/``steer`` None: deviation, peak yaw error and lateral offset are NaN; ``w_kmh`` None: lock-up.
    """
    t = np.asarray(t, dtype=np.float64)
    dt = float(np.median(np.diff(t)))
    if onset_index is None:
        braking = np.flatnonzero(np.asarray(f_brake) > on_n)
        if braking.size == 0:
            raise ValueError(f"no brake application in this record (f_brake never exceeds {on_n} N)")
        i0 = int(braking[0])
    elif 0 <= onset_index < len(t):
        i0 = int(onset_index)
    else:
        raise ValueError(f"onset_index {onset_index} outside the record of {len(t)} samples")
    below = np.flatnonzero(np.asarray(v_kmh[i0:]) < v_eps_kmh)
    stopped = below.size > 0
    i1 = i0 + (below[0] if stopped else len(t) - 1 - i0)
    sl = slice(i0, i1 + 1)
    v_ms = np.asarray(v_kmh[sl], dtype=np.float64) / KMH_PER_MS
    distance = float(_cumtrapz(v_ms, dt)[-1])
    if yaw_rate is None or steer is None:
        yaw_err = heading_err = np.full(i1 + 1 - i0, np.nan)
    else:
        yaw_err = np.asarray(yaw_rate[sl]) - expected_yaw_rate(v_kmh[sl], steer[sl], steering_ratio, wheelbase_m)
        heading_err = _cumtrapz(yaw_err, dt)
    lateral = float(_cumtrapz(v_ms * np.sin(heading_err), dt)[-1])
    w = np.full((i1 + 1 - i0, 4), np.nan) if w_kmh is None else np.asarray(w_kmh[sl], dtype=np.float64)
    logged = ~np.isnan(w).all(axis=0)
    locks = np.where(logged, lock_times(v_kmh[sl], w, dt, v_eps_kmh), np.nan)
    locked = bool(np.nansum(locks) > 0)
    eff = ideal_distance_m / distance if distance > 0 else float("nan")
    return BrakingMetrics(
        stopped=bool(stopped),
        v0_kmh=float(v_kmh[i0]),
        distance_m=distance,
        stop_time_s=float(t[i1] - t[i0]),
        deviation_deg=float(np.degrees(abs(heading_err[-1]))),
        peak_yaw_error=float(np.abs(yaw_err).max()),
        lateral_offset_m=lateral,
        lockup=True if locked else (False if logged.all() else None),
        lock_time_s=float(np.nansum(locks)) if logged.any() else float("nan"),
        lock_time_per_wheel_s=tuple(float(x) for x in locks),
        stopping_efficiency=float(eff),
    )


def not_computed(m: BrakingMetrics, channels: Collection[str]) -> dict[str, str]:
    """The metrics of ``m`` left undefined (NaN, None) for lack of an input channel, each with what is missing
    (``{"deviation_deg": "no yaw_rate"}``); ``channels``: the channels the record has."""
    out = {}
    for name, needs in METRIC_INPUTS.items():
        missing = [c for c in needs if c not in channels]
        val = np.asarray(getattr(m, name), dtype=np.float64)  # None -> NaN
        if missing and np.isnan(val).any():
            out[name] = "no " + ", ".join(missing)
    return out
