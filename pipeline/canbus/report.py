"""Braking report for one log: per brake application the contract's metrics, and a figure."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.canbus.corpus import run_sheet_of
from pipeline.canbus.decode import DecodeParams, decode_log
from pipeline.contract import KMH_PER_MS, WHEELS, G
from pipeline.metrics import braking_metrics
from pipeline.plots import braking_figure


def braking_report(log: str | Path, db, smap, steering_ratio: float, wheelbase_m: float,
                   mu_peak: float | None = None, plot: str | Path | None = None,
                   prm: DecodeParams | None = None) -> dict[str, Any]:
    """Quality verdict and per-application metrics of ``log``; optionally a PNG per application.

    Stopping efficiency needs the surface's friction limit: ``mu_peak``, or the run sheet's ideal distance.
    """
    log = Path(log)
    res = decode_log(log, db, smap, prm)
    sheet = run_sheet_of(log) or {}
    out: dict[str, Any] = {"log": str(log), "quality": res.report.as_dict(), "applications": []}
    for j, (a, df) in enumerate(res.episodes):
        w = np.stack([df[f"w_{x}"] for x in WHEELS], axis=1)
        v0 = float(df["v"][a.onset - a.start])
        if mu_peak:
            ideal = (v0 / KMH_PER_MS) ** 2 / (2 * mu_peak * G)
        else:
            ideal = float(sheet.get("ideal_distance_m", np.nan)) if j == 0 else float("nan")
        m = braking_metrics(df["t"], df["v"], df["yaw_rate"], df["steer"], df["f_brake"], w,
                            steering_ratio=steering_ratio,
                            wheelbase_m=wheelbase_m, ideal_distance_m=ideal)
        entry = {"index": j, "t_onset_s": round(a.onset * 0.02, 3), **m.as_dict()}
        if plot:
            p = Path(plot)
            path = p if len(res.episodes) == 1 else p.with_name(f"{p.stem}_{j}{p.suffix}")
            u = np.stack([df[f"u_{x}"] for x in WHEELS], axis=1) if "u_fl" in df else None
            braking_figure(df["t"], df, f"{log.name} #{j}", path, u, df["t"] if u is not None else None)
            entry["plot"] = str(path)
        out["applications"].append(entry)
    out["partial_applications"] = res.partial_applications
    return out
