"""The track logger: one simulated run → a raw CAN log plus its run-sheet sidecar (JSON), as on a test track."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from pipeline.canbus.dbc import file_sha256
from pipeline.canbus.encode import BusFaults, encode_run
from pipeline.canbus.logs import write_log
from pipeline.canbus.signalmap import SignalMap
from pipeline.fileio import write_json
from pipeline.sim.runner import Trace


def run_sheet(trace: Trace, i: int, **fields: Any) -> dict[str, Any]:
    """The sidecar describing episode ``i`` of a trace: what a test engineer notes for each run."""
    spec = trace.specs[i]
    return {
        "scenario": spec.scenario, "surface": spec.surface, "v0_kmh": round(spec.v0_kmh, 3),
        "controller": trace.controller, "seed": spec.seed, "f_brake_target_n": round(spec.f_brake_target, 2),
        "pedal_ramp_s": spec.pedal_ramp_s, "t_brake_s": round(spec.t_brake_s, 4), "mu_scale": round(spec.mu_scale, 4),
        "ideal_distance_m": round(spec.ideal_distance_m(), 4), "vehicle": trace.sim_config.car.name,
        "road": {"curvature": spec.layout.curvature, "segments": [asdict(s) for s in spec.layout.segments]},
        **fields,
    }


def record_run(trace: Trace, i: int, log_path: str | Path, db: Database, smap: SignalMap, sheet: dict[str, Any],
               start_time: float, faults: BusFaults | None = None) -> dict[str, Any]:
    """Encode episode ``i``, write the log and ``<log>.json`` atomically; returns the completed run sheet."""
    log_path = Path(log_path)
    msgs = encode_run(db, smap, trace.frames[i], trace.commands[i], int(trace.n_frames[i]),
                      {"master_pressure": trace.channel("pm")[i]}, start_time=start_time, faults=faults)
    write_log(log_path, msgs)
    sheet = {**sheet, "log_file": log_path.name, "log_sha256": file_sha256(log_path), "n_frames": len(msgs),
             "start_time": start_time, "faults": asdict(faults or BusFaults())}
    write_json(log_path.with_name(log_path.name + ".json"), sheet)
    return sheet
