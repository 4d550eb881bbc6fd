"""Braking report for one log: per brake application the contract's metrics, and a figure.

A car that logs fewer channels than the test car (no yaw rate, steering or wheel pressures) still gets its
report: the metrics a missing channel feeds are NaN and named (``not_computed``), the figure leaves absent traces
out and says so. The steering ratio and wheelbase (for the expected yaw rate) come from the caller, else from the
signal map's ``vehicle_params: {steering_ratio, wheelbase_m}`` (:attr:`SignalMap.vehicle_params`), else the
test car's. Each stop is measured from its application's own onset (the pre-roll may hold an earlier tap).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.canbus.corpus import run_sheet_of
from pipeline.canbus.decode import DecodeParams, decode_log
from pipeline.canbus.resample import GRID_DT
from pipeline.canbus.signalmap import VEHICLE_PARAMS, SignalMap
from pipeline.contract import ACTION_CHANNELS, KMH_PER_MS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS, G
from pipeline.metrics import braking_metrics, not_computed

REPORT_CHANNELS = ("v", "f_brake", *WHEEL_SPEED_CHANNELS, "yaw_rate", "steer", *PRESSURE_CHANNELS)
"""What the report reads; ``v`` and ``f_brake`` are required (they find the brake applications)."""
FIGURE_TRACES = (*WHEEL_SPEED_CHANNELS, *PRESSURE_CHANNELS)
"""The figure's traces; the valve codes (``u_*``) join them when the map has any."""


def car_geometry(smap: SignalMap, steering_ratio: float | None = None,
                 wheelbase_m: float | None = None) -> dict[str, Any]:
    """Steering ratio and wheelbase (m) with where each came from: the arguments, the map, the test car.

    ``assumed``: the values taken from the test car for a map of another vehicle (worth a note to the user).
    """
    from pipeline.sim.params import VehicleParams  # numba-free

    car, mapped = VehicleParams(), smap.vehicle_params
    given = {"steering_ratio": steering_ratio, "wheelbase_m": wheelbase_m}
    out: dict[str, Any] = {"source": {}, "assumed": []}
    for k in VEHICLE_PARAMS:
        if given[k]:
            out[k], out["source"][k] = float(given[k]), "command line"
        elif k in mapped:
            out[k], out["source"][k] = mapped[k], "signal map"
        else:
            out[k], out["source"][k] = float(getattr(car, k)), f"test car ({car.name})"
            if smap.vehicle != car.name:
                out["assumed"].append(k)
    return out


def valve_codes(df: dict[str, np.ndarray]) -> np.ndarray | None:
    """The valve codes ``(T, 4)`` of an episode for the figure, NaN in a wheel whose ``u_*`` the map lacks; None
    when no valve code is mapped (a car without an HCU command on its bus)."""
    if not any(c in df for c in ACTION_CHANNELS):
        return None
    n = len(df["t"])
    return np.stack([np.asarray(df[c], np.float64) if c in df else np.full(n, np.nan) for c in ACTION_CHANNELS],
                    axis=1)


def braking_report(log: str | Path, db, smap: SignalMap, steering_ratio: float | None = None,
                   wheelbase_m: float | None = None, mu_peak: float | None = None, plot: str | Path | None = None,
                   prm: DecodeParams | None = None) -> dict[str, Any]:
    """Quality verdict and per-application metrics of ``log``; optionally a PNG per application.

    Stopping efficiency needs the surface's friction limit: ``mu_peak``, or the run sheet's ideal distance.
    ``missing_channels``: what the map does not provide; per application ``not_computed`` (metric -> reason) and,
    with a plot, ``plot_left_out`` (the absent traces). Without any stop, ``quality.no_episode`` says why.
    """
    log = Path(log)
    prm = dataclasses.replace(prm or DecodeParams(), segment="applications")  # stops, whatever decode.segment says
    geo = car_geometry(smap, steering_ratio, wheelbase_m)
    res = decode_log(log, db, smap, prm)
    sheet = run_sheet_of(log) or {}
    out: dict[str, Any] = {"log": str(log), "quality": res.report.as_dict(), "vehicle_params": geo,
                           "missing_channels": [c for c in REPORT_CHANNELS if c not in smap.channels],
                           "applications": []}
    for j, (a, df) in enumerate(res.episodes):
        w = np.stack([df.get(c, np.full(len(df["t"]), np.nan)) for c in WHEEL_SPEED_CHANNELS], axis=1)
        v0 = float(df["v"][a.onset - a.start])
        if mu_peak:
            ideal = (v0 / KMH_PER_MS) ** 2 / (2 * mu_peak * G)
        else:
            ideal = float(sheet.get("ideal_distance_m", np.nan)) if j == 0 else float("nan")
        m = braking_metrics(df["t"], df["v"], df.get("yaw_rate"), df.get("steer"), df["f_brake"], w,
                            steering_ratio=geo["steering_ratio"], wheelbase_m=geo["wheelbase_m"],
                            ideal_distance_m=ideal, v_eps_kmh=prm.v_eps_kmh, on_n=prm.brake_on_n,
                            onset_index=a.onset - a.start)
        entry = {"index": j, "t_onset_s": round(a.onset * GRID_DT, 3), **m.as_dict(),
                 "not_computed": not_computed(m, df)}
        if plot:
            from pipeline.plots import braking_figure  # matplotlib loads only for a figure

            p = Path(plot)
            path = p if len(res.episodes) == 1 else p.with_name(f"{p.stem}_{j}{p.suffix}")
            u = valve_codes(df)
            braking_figure(df["t"], df, f"{log.name} #{j}", path, u, df["t"] if u is not None else None)
            entry["plot"] = str(path)
            entry["plot_left_out"] = [c for c in FIGURE_TRACES + (ACTION_CHANNELS if u is not None else ())
                                      if c not in df]
        out["applications"].append(entry)
    out["partial_applications"] = res.partial_applications
    return out
