"""Stage ``evaluate``: the learned policy against ``abs``, ``rule`` and ``no_control`` on the simulated test car —
in-distribution (40 km/h, three straights) and out-of-distribution (the paper's 7 scenarios at their speeds) —
tables in the paper's layout with the paper's own figures beside ours, and the promotion decision.

Outputs ``data/eval/`` (``in_distribution.md/.csv``, ``out_of_distribution.md/.csv``, ``results.json`` with
every run's metrics, ``promotion.json/.md``) and ``metrics/evaluate.json`` (one key per suite x scenario x
controller x metric). One MLflow run tagged with the policy version and the training runs; the evaluated
version gets alias ``challenger``, and ``champion`` only when :func:`pipeline.evaluate.promote.decide` says so.
"""

from __future__ import annotations

import json
from pathlib import Path

import mlflow

from pipeline import tracking
from pipeline.config import evaluate_config, load_params
from pipeline.evaluate.promote import Gates, decide
from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST, Results, run_suite
from pipeline.evaluate.tables import csv_text, markdown, read_paper, summarise
from pipeline.fileio import atomic_dir, write_json, write_text
from pipeline.policy import checkpoint
from pipeline.policy.act import PolicyController
from pipeline.sim.campaign import TRACKS
from pipeline.sim.controllers import make_controller
from pipeline.stages.train_policy import REGISTERED_MODEL, REGISTRY_FILE

CONTROLLERS = ("policy", "abs", "rule", "no_control")
METRICS = {"distance_m": "distance_m", "deviation_deg": "deviation_deg", "lock_time_s": "lock_time_s",
           "stopping_efficiency": "efficiency"}  #: metric key -> summary (Cell) field
SCORE_TAG = "ood_mean_efficiency"


def run(params_path: str | Path = "params.yaml", policy_dir: str | Path = "data/policy",
        out: str | Path = "data/eval", metrics_path: str | Path = "metrics/evaluate.json",
        paper_tables: str | Path | None = None) -> dict:
    params = load_params(params_path)
    cfg = evaluate_config(params)
    policy = checkpoint.load(policy_dir)
    reg = json.loads((Path(policy_dir) / REGISTRY_FILE).read_text())
    paper = read_paper(paper_tables) if paper_tables and Path(paper_tables).is_file() else {}
    track = TRACKS[cfg.track]

    def controllers():
        return {"policy": PolicyController(policy), **{c: make_controller(c) for c in CONTROLLERS[1:]}}

    suites = {s.name: (s, run_suite(s, controllers(), cfg.repetitions, cfg.seed, track))
              for s in (IN_DIST, OUT_OF_DIST)}
    tags = {"policy_version": str(reg["version"]), "train_policy_run_id": reg["run_id"],
            "dynamics_run_id": reg.get("dynamics_run_id", ""), "dataset_digest": reg.get("dataset_digest", "")}
    with tracking.stage_run("evaluate", {"evaluate": params.get("evaluate", {})}, tags=tags), \
            atomic_dir(out) as tmp:
        flat = {}
        for name, (suite, res) in suites.items():
            cells = {sc: {c: summarise(reps) for c, reps in row.items()} for sc, row in res.items()}
            speeds = {sc: suite.speed(sc) for sc in suite.scenarios}
            write_text(tmp / f"{name}.md", markdown(cells, CONTROLLERS, speeds, paper if name == OUT_OF_DIST.name
                                                    else None))
            write_text(tmp / f"{name}.csv", csv_text(cells, speeds, paper if name == OUT_OF_DIST.name else None))
            for sc, row in cells.items():
                for c, x in row.items():
                    flat |= {f"{name}.{sc}.{c}.{k}": getattr(x, field) for k, field in METRICS.items()}
                    flat[f"{name}.{sc}.{c}.lockup"] = float(x.lockup)
        write_json(tmp / "results.json", {name: res for name, (_, res) in suites.items()})
        decision = promotion(suites, cfg, reg)
        write_json(tmp / "promotion.json", decision)
        write_text(tmp / "promotion.md", decision["summary"] + "\n")
        mlflow.log_metrics(flat)
        mlflow.log_metrics({"promotion.score": decision["score"], "promotion.promoted": float(decision["promoted"])})
        mlflow.set_tags({"promotion": "champion" if decision["promoted"] else "challenger"})
        mlflow.log_artifacts(str(tmp))
    write_json(metrics_path, flat | {"promotion.score": decision["score"],
                                     "promotion.promoted": float(decision["promoted"])})
    return decision


def promotion(suites: dict[str, tuple[object, Results]], cfg, reg: dict) -> dict:
    """Alias the evaluated version ``challenger``; gate it on every scenario of both suites, score it on the OOD
    suite against the current champion, alias ``champion`` when it passes; the reasons go on the version."""
    client = mlflow.MlflowClient()
    version = str(reg["version"])
    client.set_registered_model_alias(REGISTERED_MODEL, "challenger", version)
    candidate = {f"{name}/{sc}": row["policy"] for name, (_, res) in suites.items() for sc, row in res.items()}
    ood = [k for k in candidate if k.startswith(OUT_OF_DIST.name + "/")]
    champ = tracking.alias_version(REGISTERED_MODEL, "champion")
    champ_score = float(champ.tags[SCORE_TAG]) if champ and SCORE_TAG in champ.tags else None
    d = decide(candidate, tuple(candidate), champ_score, Gates(cfg.max_deviation_deg), score_on=ood)
    client.set_model_version_tag(REGISTERED_MODEL, version, SCORE_TAG, f"{d.score:.6f}")
    client.set_model_version_tag(REGISTERED_MODEL, version, "promotion", "champion" if d.promote else "rejected")
    if d.promote:
        client.set_registered_model_alias(REGISTERED_MODEL, "champion", version)
    before = f"version {champ.version} ({champ_score})" if champ else "none"
    summary = (f"reinvbc-policy version {version}: {'promoted to champion' if d.promote else 'stays challenger'}"
               f" — OOD mean stopping efficiency {d.score:.3f}; champion before: {before}"
               + "".join(f"\n- {r}" for r in d.reasons))
    return {"version": int(version), "promoted": d.promote, "score": d.score,
            "champion_before": int(champ.version) if champ else None, "reasons": list(d.reasons), "summary": summary}
