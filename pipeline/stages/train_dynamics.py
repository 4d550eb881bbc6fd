"""Stage ``train_dynamics``: the causal-graph model (the paper's GRU modules, or with ``dynamics.graph: physics`` the
braking car's equations for hydraulics, wheels and speed), its two baselines, and the validation the paper shows.

Outputs ``data/dynamics/`` (``model.pt`` + ``config.json``, ``validation.json``/``.md`` — with the closed-loop check
from the brake onset, ``closed_loop.py`` — ``horizon_errors.csv``,
roll-out figures, the causal-graph figure), ``metrics/dynamics.json`` (the headline errors,
:func:`pipeline.stages.headlines.dynamics`); one MLflow run (``train_dynamics <graph> seed <s> [<profile> <params
digest>]``, with a description) with the dataset as its input, parameters, per-epoch curves (``train/<model>/``,
``valid/<model>/``), the headline errors (on the logged model, with the dataset), the full validation as artefacts,
figures and the model as an MLflow pyfunc model (weights as artefacts, no pickle). The outputs hold no run id: the
run is found by the weights' hash (tag ``weights_sha256``), so the same inputs and seed give the same files.
"""

from __future__ import annotations

import csv
import dataclasses
import warnings
from pathlib import Path

import mlflow
import numpy as np
import torch

from pipeline import recovery, run_names, tracking
from pipeline.canbus.dbc import file_sha256
from pipeline.config import dynamics_config, load_params
from pipeline.dataset import dataset_digest, read_manifest
from pipeline.dynamics import checkpoint
from pipeline.dynamics.baselines import MLPEnsemble, train_ensemble
from pipeline.dynamics.closed_loop import LOCK_WEIGHT, by_controller, loop_error, rule_by_surface
from pipeline.dynamics.data import Normaliser, load_split
from pipeline.dynamics.graph import draw, graph_for
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.train import fit_worlds, train
from pipeline.dynamics.validate import GROUPS, HORIZONS, error_curve, metrics, plot_rollout, rollout
from pipeline.fileio import atomic_dir, check_apart, write_json, write_text
from pipeline.stages import headlines

MODELS = ("causal_gru", "paper_gru", "gru_one_step", "mlp_ensemble")
#: how the tables name the models: ``causal_gru`` is the model this stage keeps, whichever graph it has;
#: ``paper_gru`` the paper's four GRU modules trained with the same recipe, beside a physics graph
LABELS = {"causal_gru": "causal_gru", "paper_gru": "paper_gru (paper's graph)", "gru_one_step": "gru_one_step",
          "mlp_ensemble": "mlp_ensemble"}
CLOSED_LOOP_MODELS = ("causal_gru", "paper_gru")  #: the models whose closed loop from the onset is checked
CHECK = headlines.CHECK  #: key prefix of the recorded controllers' closed loop (``closed_loop.by_controller``)
DRAWS = 4  #: model roll-outs per recorded run in that check, for a model that draws worlds or latents
#: an epoch record's key (``dynamics/train.py``) -> its curve's key, for model ``{m}``
CURVES = {"train_nll": "train.{m}.nll", "horizon": "train.{m}.horizon", "val_rollout_error": "valid.{m}.rollout_error",
          "val_closed_loop_error": "valid.{m}.closed_loop_error"}


@recovery.claims("out", "metrics_path")
def run(params_path: str | Path = "params.yaml", decoded: str | Path = "data/decoded",
        out: str | Path = "data/dynamics", metrics_path: str | Path = "metrics/dynamics.json") -> dict:
    params = load_params(params_path)
    check_apart(metrics_path, [params_path, decoded, out], "the metrics file")
    cfg = dynamics_config(params)
    torch.set_num_threads(cfg.threads)
    device = cfg.resolved_device()
    train_eps, val_eps = load_split(decoded, "train"), load_split(decoded, "val")
    norm = Normaliser.fit(train_eps)
    physics = cfg.graph == "physics"
    manifest = read_manifest(decoded)
    labels = manifest.set_index("episode_id")["surface"].fillna("").astype(str)
    surfaces = labels.reindex(list(train_eps.ids)).fillna("")
    val_surfaces = list(labels.reindex(list(val_eps.ids)).fillna(""))
    mcfg = ModelConfig(cfg.h, cfg.hidden, cfg.fc, cfg.dropout, graph_for(cfg.graph, cfg.planar), cfg.latent,
                       tuple(train_eps.ids) if physics else (), cfg.substeps,
                       tuple(surfaces) if physics else (), physics and cfg.sensor_lag, cfg.worlds,
                       cfg.world_spread, physics and cfg.pitch, physics and cfg.valve_delay, cfg.known_gains(),
                       physics and cfg.coupled, physics and cfg.planar, cfg.road_materials(),
                       cfg.timing_start())
    gru = ModelConfig(cfg.h, cfg.hidden, cfg.fc, cfg.dropout, latent=cfg.latent)  # the paper's graph (baselines)
    digest = dataset_digest(manifest)

    def replay(model) -> torch.Tensor:
        """Open-loop predictions of the validation runs; a physics graph replays each in its own fitted world."""
        physical = getattr(getattr(model, "cfg", None), "physics", False)
        own = fit_worlds(model, val_eps, surfaces=val_surfaces) if physical else None
        return rollout(model, val_eps, cfg.h, device, own)

    def val_score(model) -> float:
        return metrics(replay(model), val_eps, cfg.h, norm.obs_std)["normalised_rmse@full"]

    def loop_check(model) -> dict[str, float]:
        """The validation runs of the recorded deterministic controllers braked again in the model, and the
        error ``dynamics.select: closed_loop`` picks by (``closed_loop.py``)."""
        mc = getattr(model, "cfg", None)
        draws = DRAWS if getattr(mc, "physics", False) or getattr(mc, "latent", 0) else 1
        res = by_controller(model, val_eps, manifest, cfg.h, draws=draws, seed=cfg.train.seed, device=device)
        error = loop_error(res)
        return res | ({"error": error} if np.isfinite(error) else {})

    def check(model) -> float:
        return loop_check(model).get("error", float("inf"))

    section = params.get("dynamics", {})
    name = run_names.run_name("train_dynamics", f"{cfg.graph} seed {cfg.train.seed}", params_path, section)
    tags = {"dataset_digest": digest, "device": device, **run_names.profile_tag(params_path)}
    with tracking.stage_run("train_dynamics", {"dynamics": section}, tags=tags, name=name), \
            atomic_dir(out, marker=checkpoint.WEIGHTS) as tmp:
        dataset = tracking.log_dataset(decoded, context="training")

        def log(prefix):
            return lambda epoch, rec: tracking.log_metrics(
                {CURVES[k].format(m=prefix): v for k, v in rec.items() if k in CURVES}, step=epoch)

        torch.manual_seed(cfg.train.seed)
        ours, history = train(DynamicsModel(mcfg, norm.state()), train_eps, cfg.train, val_score,
                              log("causal_gru"), device, check=check)
        models = {"causal_gru": ours}
        if cfg.baselines and physics:  # the paper's model beside ours, the same recipe and seed
            torch.manual_seed(cfg.train.seed)
            models["paper_gru"], _ = train(DynamicsModel(gru, norm.state()), train_eps, cfg.train, val_score,
                                           log("paper_gru"), device, check=check)
        if cfg.baselines:
            one = dataclasses.replace(cfg.train, m=1)
            torch.manual_seed(cfg.train.seed)
            models["gru_one_step"], _ = train(DynamicsModel(gru, norm.state()), train_eps, one, val_score,
                                              log("gru_one_step"), device)
            ens = MLPEnsemble(cfg.h, norm.state(), cfg.ensemble_members)
            models["mlp_ensemble"] = train_ensemble(ens, train_eps, cfg.ensemble_epochs, cfg.train.batch,
                                                    cfg.ensemble_lr, cfg.train.seed, device)
        results, curves = {}, {}
        for name, model in models.items():
            model.eval()
            pred = replay(model)
            results[name] = metrics(pred, val_eps, cfg.h, norm.obs_std)
            curves[name] = error_curve(pred, val_eps, cfg.h, norm.obs_std)
            if name == "causal_gru":
                for e in range(min(cfg.plots, len(val_eps))):
                    plot_rollout(pred, val_eps, e, tmp / "plots" / f"rollout_{val_eps.ids[e]}.png",
                                 f"{val_eps.ids[e]}: model roll-out (orange) vs recorded (blue)")
        for name in CLOSED_LOOP_MODELS:
            if name in models:
                loop = rule_by_surface(models[name], val_eps, manifest, cfg.h, device=device)
                results[name] |= {f"closed_loop.{k}": v for k, v in loop.items()}
                results[name] |= {f"{CHECK}.{k}": v for k, v in loop_check(models[name]).items()}
        checkpoint.save(ours, tmp, {"dataset_digest": digest, "val_episodes": val_eps.ids, "history": history})
        mlflow.set_tag(tracking.WEIGHTS_TAG, file_sha256(tmp / checkpoint.WEIGHTS))
        write_json(tmp / "validation.json", results)
        write_text(tmp / "validation.md", comparison_table(results))
        _write_curves(tmp / "horizon_errors.csv", curves)
        draw(str(tmp / "causal_graph.png"), mcfg.graph)
        for f in ["validation.json", "validation.md", "horizon_errors.csv", "causal_graph.png"]:
            mlflow.log_artifact(str(tmp / f))
        mlflow.log_artifacts(str(tmp / "plots"), artifact_path="plots")
        summary = headlines.dynamics(results)
        tracking.log_metrics(summary, model_id=log_pyfunc(tmp, ours).model_id, dataset=dataset)
        best = " · ".join(f"{m} {r['normalised_rmse@full']:.3g}" for m, r in results.items())
        tracking.describe(f"Trained the `{cfg.graph}` dynamics model (seed {cfg.train.seed}, up to "
                          f"{cfg.train.epochs} epochs{', with both baselines' if cfg.baselines else ''}) on "
                          f"{len(train_eps)} training episodes of dataset `{digest[:16]}`, validated on "
                          f"{len(val_eps)}: normalised RMSE over the full roll-out {best}. Model in `{out}` "
                          f"(`model.pt`, `validation.md`), logged as model `dynamics_model`; headline figures in "
                          f"`{metrics_path}`, every validation figure in the artefact `validation.json`.")
    write_json(metrics_path, summary)
    return results


def comparison_table(results: dict[str, dict[str, float]]) -> str:
    """Markdown: full-horizon RMSE per group, final-speed and stop-time errors, one column per model."""
    names = [m for m in MODELS if m in results]
    rows = [f"{g} RMSE, full episode" for g in GROUPS] + ["normalised RMSE, full episode",
                                                           "final speed error (km/h)", "stop time error (s)"]
    keys = [f"{g}.rmse@full" for g in GROUPS] + ["normalised_rmse@full", "final_speed_error_kmh",
                                                  "stop_time_error_s"]
    out = ["| metric | " + " | ".join(LABELS[n] for n in names) + " |", "|---|" + "---|" * len(names)]
    for label, key in zip(rows, keys, strict=True):
        vals = [results[n][key] for n in names]
        best = min(vals)
        out.append(f"| {label} | " + " | ".join(f"**{v:.3g}**" if v == best else f"{v:.3g}" for v in vals) + " |")
    horizon_rows = []
    for h in HORIZONS:
        tag = "full" if h is None else str(h)
        vals = " | ".join(f"{results[n][f'speed.rmse@{tag}']:.3g}" for n in names)
        horizon_rows.append(f"| speed RMSE, first {tag} steps | {vals} |")
    loops = {LABELS[n]: results[n] for n in CLOSED_LOOP_MODELS if n in results}
    return "\n".join(out + horizon_rows) + "\n" + closed_loop_table(loops) + check_table(loops)


def check_table(models: dict[str, dict[str, float]]) -> str:
    """Markdown: the recorded deterministic controllers braked again inside each model from the onset
    (``closed_loop.by_controller``): distance over the recording's and the lock-up verdicts, a row per controller,
    surface and model; then each model's error (the figure ``dynamics.select: closed_loop`` picks by)."""
    cells = [(k.split(".")[1], k.split(".")[2], name, res) for name, res in models.items() for k in res
             if k.startswith(f"{CHECK}.") and k.endswith(".distance_ratio")]
    if not cells:
        return ""
    out = ["", "Closed loop from the brake onset against the recordings (the validation runs of each recorded "
           "deterministic controller, braked again by it inside the model; target: distance within 10 %, the same "
           "lock-up verdict; * = the model has no world of that surface, left out of the error; with `dynamics."
           "select: closed_loop` these runs also picked the model, so the figures flatter it):", "",
           "| controller | surface | model | distance, model / recorded | lock-up, model (share) | recorded |",
           "|---|---|---|---|---|---|"]
    for ctl, s, name, res in sorted(cells):
        k = f"{CHECK}.{ctl}.{s}"
        star = "" if res.get(k + ".known_surface", 1.0) else " *"
        out.append(f"| {ctl} | {s}{star} | {name} | {res[k + '.distance_ratio']:.3f} | "
                   f"{res[k + '.lock_model']:.2f} | {res[k + '.lock_recorded']:.2f} |")
    errors = " · ".join(f"{name} {res[f'{CHECK}.error']:.3f}" for name, res in models.items()
                        if f"{CHECK}.error" in res)
    return "\n".join(out) + (f"\n\nClosed-loop error (mean |ratio − 1| + {LOCK_WEIGHT:g} × lock-up "
                             f"disagreement): {errors}\n")


def closed_loop_table(models: dict[str, dict[str, float]]) -> str:
    """Markdown: the rule braking inside each model (name -> its results) from the brake onset vs its recordings
    (``closed_loop.py``), a row per surface and model."""
    rows = [(s, name, res) for name, res in models.items()
            for s in sorted({k.split(".")[1] for k in res if k.startswith("closed_loop.")})]
    if not rows:
        return ""
    out = ["", "Closed loop from the brake onset (`rule` acting on the model's predictions, validation runs "
           "recorded with `rule`):", "",
           "| surface | model | mean ax, model (m/s²) | model, 10–90 % of draws | recorded | stop time, model (s) "
           "| recorded |", "|---|---|---|---|---|---|---|"]
    for s, name, res in sorted(rows, key=lambda r: r[0]):
        r = {k: res[f"closed_loop.{s}.{k}"]
             for k in ("ax_model", "ax_model_p10", "ax_model_p90", "ax_recorded", "stop_s_model", "stop_s_recorded")}
        out.append(f"| {s} | {name} | {r['ax_model']:.3g} | {r['ax_model_p10']:.3g} … {r['ax_model_p90']:.3g} | "
                   f"{r['ax_recorded']:.3g} | {r['stop_s_model']:.3g} | {r['stop_s_recorded']:.3g} |")
    return "\n".join(out) + "\n"


def _write_curves(path: Path, curves: dict[str, np.ndarray]) -> None:
    n = max(len(c) for c in curves.values())
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", *curves])
        for k in range(n):
            w.writerow([k + 1, *[("" if k >= len(c) or np.isnan(c[k]) else f"{c[k]:.5f}") for c in curves.values()]])


def log_pyfunc(folder: Path, model: DynamicsModel):
    """The model as an MLflow pyfunc model from code, with a tensor signature; returns MLflow's ``ModelInfo``."""
    from mlflow.models import infer_signature

    h = model.cfg.h
    example = {"window": np.zeros((1, h, 18), np.float32), "u": np.full((1, 4), 3, np.int64),
               "driver_next": np.zeros((1, 18), np.float32)}
    signature = infer_signature(example, np.zeros((1, 18), np.float32))
    code = Path(__file__).resolve().parents[1] / "dynamics" / "mlflow_model.py"
    with warnings.catch_warnings():  # MLflow nags about input examples; the signature is explicit
        warnings.simplefilter("ignore", UserWarning)
        return mlflow.pyfunc.log_model(name="dynamics_model", python_model=str(code),
                                artifacts={"model_dir": str(folder)}, signature=signature,
                                pip_requirements=["torch==2.13.0", "numpy"])
