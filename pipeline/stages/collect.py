"""Stage ``collect``: the paper's 36-run campaign on the simulated test car, written as raw CAN logs.

Outputs ``data/raw/<campaign>/`` (one log + run sheet per run, ``campaign.json``) and ``metrics/collect.json``;
one MLflow run (``collect <campaign> [<profile> <params digest>]``, with a description) with the parameters, the
campaign metrics (``campaign/`` counts, ``<controller>/<surface>/`` means) and the run sheets.
"""

from __future__ import annotations

from collections import defaultdict
from datetime import datetime
from pathlib import Path

import mlflow
import numpy as np
from tqdm import tqdm

from pipeline import recovery, run_names, tracking
from pipeline.canbus.dbc import file_sha256, load_dbc
from pipeline.canbus.encode import BusFaults
from pipeline.canbus.recorder import record_run, run_sheet
from pipeline.canbus.signalmap import load_signal_map
from pipeline.config import collect_config, load_params
from pipeline.fileio import atomic_dir, check_apart, write_json
from pipeline.sim.campaign import plan_campaign
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.sensors import SensorParams
from pipeline.sim.simulator import SimConfig

RUN_SPACING_S = 120.0  #: time between runs on the track (s), for log timestamps


def run(params_path: str | Path = "params.yaml", out_root: str | Path = "data/raw",
        signals: str | Path = "data/dbc/signals.yaml", metrics_path: str | Path = "metrics/collect.json") -> dict:
    """Simulate the campaign and write its logs; returns the campaign summary."""
    params = load_params(params_path)
    check_apart(metrics_path, [params_path, out_root, signals], "the metrics file")
    cfg = collect_config(params)
    smap = load_signal_map(signals)
    db = load_dbc(smap.dbc_path)
    smap.validate(db)
    plans = plan_campaign(cfg.campaign)
    sim_cfg = SimConfig(sensors=SensorParams(noise_scale=cfg.noise_scale))
    t0 = datetime.fromisoformat(cfg.start_time).timestamp()
    out = Path(out_root) / cfg.campaign.name
    dbc_sha = file_sha256(smap.dbc_path)
    sheets, metrics = [], []
    with recovery.claim(out, metrics_path):  # cleans what a killed collect left, holds the folders while it runs
        with atomic_dir(out, marker="campaign.json") as tmp, \
                tqdm(total=len(plans), desc="collect", unit="run") as bar:
            for controller in cfg.campaign.controllers:
                batch = [p for p in plans if p.controller == controller]
                trace = run_episodes([p.spec for p in batch], make_controller(controller), sim_cfg)
                for i, plan in enumerate(batch):
                    n = plans.index(plan)
                    faults = BusFaults(cfg.fault_drop, cfg.fault_bad_checksum, seed=plan.spec.seed)
                    sheet = run_sheet(trace, i, run_id=plan.run_id, split=plan.split, campaign=cfg.campaign.name,
                                      track=cfg.campaign.track, dbc=smap.dbc_path.name, dbc_sha256=dbc_sha)
                    sheets.append(record_run(trace, i, tmp / f"{plan.run_id}.{cfg.log_format}", db, smap, sheet,
                                             t0 + n * RUN_SPACING_S, faults))
                    metrics.append((plan, trace.metrics(i)))
                    bar.update()
            summary = summarise(cfg.campaign.name, sheets, metrics)
            write_json(tmp / "campaign.json", summary)
        write_json(metrics_path, summary["metrics"])
        section = params.get("collect", {})
        tags = {"campaign": cfg.campaign.name, **run_names.profile_tag(params_path)}
        with tracking.stage_run("collect", {"collect": section}, tags=tags,
                                name=run_names.run_name("collect", cfg.campaign.name, params_path, section)):
            tracking.log_metrics(summary["metrics"], group="campaign")
            for sheet_file in sorted(out.glob("*.json")):
                mlflow.log_artifact(str(sheet_file), artifact_path="run_sheets")
            m = summary["metrics"]
            tracking.describe(f"Simulated campaign `{cfg.campaign.name}` on the {cfg.campaign.track}: {m['n_runs']} "
                              f"runs ({m['n_train']} train, {m['n_val']} validation; controllers "
                              f"{', '.join(cfg.campaign.controllers)}), {m['n_frames']} CAN frames, written as "
                              f"{cfg.log_format} logs + run sheets to `{out}` (the run sheets also as artefacts "
                              f"`run_sheets/`); headline figures in `{metrics_path}`.")
    return summary


def summarise(campaign: str, sheets: list[dict], metrics: list) -> dict:
    """Campaign counts and per-cell means (controller × surface) of the contract metrics."""
    cells = defaultdict(list)
    for plan, m in metrics:
        cells[f"{plan.controller}.{plan.spec.surface}"].append(m)
    flat = {"n_runs": len(sheets), "n_frames": int(sum(s["n_frames"] for s in sheets)),
            "n_train": sum(s["split"] == "train" for s in sheets), "n_val": sum(s["split"] == "val" for s in sheets)}
    for cell, ms in sorted(cells.items()):
        flat[f"{cell}.distance_m"] = float(np.mean([m.distance_m for m in ms]))
        flat[f"{cell}.deviation_deg"] = float(np.mean([m.deviation_deg for m in ms]))
        flat[f"{cell}.lockup_share"] = float(np.mean([m.lockup for m in ms]))
    return {"campaign": campaign, "runs": [s["run_id"] for s in sheets], "metrics": flat}
