"""Stage ``evaluate``: the learned policy against ``abs``, ``rule`` and ``no_control`` on the simulated test car —
in-distribution (40 km/h, three straights) and out-of-distribution (the paper's 7 scenarios at their speeds) —
tables in the paper's layout with the paper's own figures beside ours, the reality gap (HIL rig vs test track),
the model-vs-car gap, the robustness sweep, time-series plots, and the promotion decision.

Outputs ``data/eval/``:

- ``in_distribution.md/.csv/.png``, ``out_of_distribution.md/.csv/.png``: the paper's tables and bar charts;
- ``reality_gap.md/.csv`` (policy, OOD suite, rig vs track), ``model_gap.md/.csv`` (the policy's episodes, and in
  distribution ``abs``'s and ``rule``'s, in the learned model vs on the car from the same start),
  ``robustness.md/.csv`` (policy vs ``abs`` per variant);
- ``episodes/<suite>.parquet``: every evaluation episode on the 50 Hz grid; ``timeseries/<suite>/*.png``: the
  first repetition of the policy and ``abs`` per scenario (speeds, slips, pressures, valve codes);
- ``campaign/``: the policy's in-distribution runs as raw CAN logs + run sheets (``reinvbc iterate`` adds them to
  the next dataset); ``results.json`` (every run's metrics), ``promotion.json/.md``.

``metrics/evaluate.json`` has one key per suite x scenario x controller x metric, and the gap and robustness
keys. One MLflow run tagged with the policy version and the training runs; the evaluated version gets alias
``challenger``, and ``champion`` only when :func:`pipeline.evaluate.promote.decide` says so. The version is the
one registered with the policy's weights (:func:`pipeline.stages.train_policy.registered`).
"""

from __future__ import annotations

import statistics
from pathlib import Path

import mlflow
import numpy as np
from tqdm import tqdm

from pipeline import recovery, tracking
from pipeline.canbus.build import decode_context
from pipeline.config import evaluate_config, load_params
from pipeline.contract import DT_CONTROL, OBS_CHANNELS
from pipeline.dynamics import checkpoint as dyn_checkpoint
from pipeline.dynamics.env import controller_act
from pipeline.evaluate.bar import Bar
from pipeline.evaluate.bar import markdown as bar_markdown
from pipeline.evaluate.gap import GAP_FIELDS, gap_markdown, platform_gap
from pipeline.evaluate.iteration import write_campaign
from pipeline.evaluate.model_gap import model_gap_markdown, model_vs_sim
from pipeline.evaluate.promote import Gates, decide
from pipeline.evaluate.robustness import ROBUST_FIELDS, robustness_csv, robustness_markdown, robustness_rows
from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST, SuiteRun, run_suite
from pipeline.evaluate.tables import csv_text, markdown, read_paper, summarise
from pipeline.evaluate.variants import PLATFORMS, ROBUSTNESS, on_platform, platform
from pipeline.fileio import atomic_dir, atomic_path, check_apart, write_json, write_text
from pipeline.plots import braking_figure, suite_bars
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy, PolicyController, rollout_act
from pipeline.sim.controllers import make_controller
from pipeline.stages.train_policy import REGISTERED_MODEL, registered

CONTROLLERS = ("policy", "abs", "rule", "no_control")
PLOTTED = ("policy", "abs")  #: controllers with time-series plots
METRICS = {"distance_m": "distance_m", "deviation_deg": "deviation_deg", "lock_time_s": "lock_time_s",
           "stopping_efficiency": "efficiency"}  #: metric key -> summary (Cell) field
SCORE_TAG = "ood_mean_efficiency"
MODEL_GAP_STARTS = (0, 15)  #: model-vs-car starts: at brake onset, and 0.3 s later (steps of 20 ms)
MODEL_GAP_DRAWS = 4  #: roll-outs per car run of a model that draws per episode (physics worlds, a latent)
MODEL_GAP_REFERENCES = ("abs", "rule")  #: controllers also compared model vs car, in distribution, from the onset


@recovery.claims("out", "metrics_path")
def run(params_path: str | Path = "params.yaml", policy_dir: str | Path = "data/policy",
        out: str | Path = "data/eval", metrics_path: str | Path = "metrics/evaluate.json",
        paper_tables: str | Path | None = None, dynamics: str | Path = "data/dynamics",
        signals: str | Path = "data/dbc/signals.yaml") -> dict:
    params = load_params(params_path)
    check_apart(metrics_path, [params_path, policy_dir, dynamics, signals, out], "the metrics file")
    cfg = evaluate_config(params)
    policy = checkpoint.load(policy_dir)
    reg = registered(policy_dir)
    paper = read_paper(paper_tables) if paper_tables and Path(paper_tables).is_file() else {}
    main = platform(cfg.track)

    def controllers(names=CONTROLLERS):
        return {c: PolicyController(policy) if c == "policy" else make_controller(c) for c in names}

    n_studies = 2 + cfg.reality_gap + cfg.robustness * (len(ROBUSTNESS) - 1)  # suite runs, for the progress bar
    bar = tqdm(total=n_studies, desc="evaluate", unit="study")
    suites: dict[str, SuiteRun] = {}
    for s in (IN_DIST, OUT_OF_DIST):
        suites[s.name] = run_suite(s, controllers(), cfg.repetitions, cfg.seed, main)
        bar.update()
    other = next(v for n, v in PLATFORMS.items() if n != main.name)
    gap = None
    if cfg.reality_gap:
        alt = run_suite(OUT_OF_DIST, controllers(("policy",)), cfg.repetitions, cfg.seed, other)
        rig, track = (alt, suites[OUT_OF_DIST.name]) if other.name == "hil_rig" else (suites[OUT_OF_DIST.name], alt)
        gap = platform_gap(rig, track)
        bar.update()
    robust = None
    if cfg.robustness:
        runs = {ROBUSTNESS[0].name: suites[IN_DIST.name]}
        for v in ROBUSTNESS[1:]:
            runs[v.name] = run_suite(IN_DIST, controllers(PLOTTED), cfg.repetitions, cfg.seed, on_platform(v, main))
            bar.update()
        robust = robustness_rows(runs)
    bar.close()
    model_gap = _model_gap(dynamics, policy, suites) if cfg.model_gap else None

    tags = ({"policy_version": str(reg["version"]), "train_policy_run_id": reg["run_id"],
             "dynamics_run_id": reg.get("dynamics_run_id", ""), "dataset_digest": reg.get("dataset_digest", "")}
            if reg else {"policy_version": "unregistered", "policy_dir": str(policy_dir)})
    with tracking.stage_run("evaluate", {"evaluate": params.get("evaluate", {})}, tags=tags), \
            atomic_dir(out, marker="promotion.json") as tmp:
        flat = _write_suites(tmp, suites, paper)
        verdict = Bar(cfg.max_deviation_deg).verdict(*(suites[n].results for n in (IN_DIST.name, OUT_OF_DIST.name)))
        write_text(tmp / "bar.md", "\n\n".join(f"## {n}\n\n" + bar_markdown(suites[n].results, CONTROLLERS,
                                                                             Bar(cfg.max_deviation_deg))
                                               for n in (IN_DIST.name, OUT_OF_DIST.name))
                   + f"\n\nThe ABS bar: {verdict}\n")
        flat |= {f"bar.{k}": float(bool(v)) for k, v in verdict.items()}
        if gap is not None:
            write_text(tmp / "reality_gap.md", gap_markdown(gap, paper))
            write_text(tmp / "reality_gap.csv", _csv(gap, ("speed_kmh", *GAP_FIELDS)))
            flat |= {f"reality_gap.{sc}.{k}": v for sc, g in gap.items() for k, v in g.items() if k != "speed_kmh"}
        if model_gap is not None:
            write_text(tmp / "model_gap.md", model_gap_markdown(model_gap))
            write_text(tmp / "model_gap.csv", _csv(model_gap, tuple(next(iter(model_gap.values())))))
            flat |= {f"model_gap.{sc}.{k}": v for sc, g in model_gap.items() for k, v in g.items()}
        if robust is not None:
            write_text(tmp / "robustness.md", robustness_markdown(robust))
            write_text(tmp / "robustness.csv", robustness_csv(robust))
            flat |= {f"robustness.{r['case']}.{k}": r[k] for r in robust for k in ROBUST_FIELDS[3:]}
        if cfg.log_campaign:
            db, smap, _, _ = decode_context(None, str(signals))
            (tmp / "campaign").mkdir()
            write_campaign(suites[IN_DIST.name], "policy", tmp / "campaign", db, smap, reg["version"] if reg else 0,
                           smap.dbc_path, cfg.log_format)
        write_json(tmp / "results.json", {name: r.results for name, r in suites.items()})
        decision = decide_promotion(suites, cfg, reg)
        write_json(tmp / "promotion.json", decision)
        write_text(tmp / "promotion.md", decision["summary"] + "\n")
        summary = {"promotion.score": decision["score"], "promotion.promoted": float(decision["promoted"])}
        mlflow.log_metrics(flat | summary)
        mlflow.set_tags({"promotion": "champion" if decision["promoted"] else "challenger"})
        mlflow.log_artifacts(str(tmp))
    write_json(metrics_path, flat | summary)
    if reg:
        apply_promotion(decision)  # the registry changes only once every output is written
    return decision


def _write_suites(tmp: Path, suites: dict[str, SuiteRun], paper: dict) -> dict[str, float]:
    """Tables, bar charts, episode Parquet and time-series plots of the main suites; returns their metrics."""
    flat = {}
    for name, r in suites.items():
        cells = {sc: {c: summarise(reps) for c, reps in row.items()} for sc, row in r.results.items()}
        speeds = {sc: r.suite.speed(sc) for sc in r.suite.scenarios}
        ours_paper = paper if name == OUT_OF_DIST.name else None
        write_text(tmp / f"{name}.md", markdown(cells, CONTROLLERS, speeds, ours_paper))
        write_text(tmp / f"{name}.csv", csv_text(cells, speeds, ours_paper))
        suite_bars(cells, list(CONTROLLERS), f"{name.replace('_', '-')} ({r.variant.name}, {r.repetitions} runs "
                   "each)", tmp / f"{name}.png")
        with atomic_path(tmp / "episodes" / f"{name}.parquet") as part:
            r.frame().to_parquet(part, index=False)
        for sc in r.suite.scenarios:
            for c in PLOTTED:
                _timeseries(r, sc, c, tmp / "timeseries" / name / f"{sc}_{c}.png")
        for sc, row in cells.items():
            for c, x in row.items():
                flat |= {f"{name}.{sc}.{c}.{k}": getattr(x, field) for k, field in METRICS.items()}
                flat[f"{name}.{sc}.{c}.lockup"] = float(x.lockup)
    return flat


def _timeseries(r: SuiteRun, sc: str, controller: str, path: Path) -> None:
    """The paper's appendix figure for the first repetition of ``controller`` in scenario ``sc``."""
    tr, i = r.traces[controller], r.episode(sc, 0)
    n = int(tr.n_frames[i])
    ch = {c: tr.frames[i, :n, k] for k, c in enumerate(OBS_CHANNELS)}
    m = tr.metrics(i)
    n_u = min((n + 1) // 2, tr.commands.shape[1])
    path.parent.mkdir(parents=True, exist_ok=True)
    braking_figure(tr.dt_frame * np.arange(n), ch,
                   f"{controller} — {sc} at {r.suite.speed(sc):g} km/h: {m.distance_m:.1f} m, "
                   f"{m.deviation_deg:.2f}°, lock-up {'yes' if m.lockup else 'no'}", path,
                   u=tr.commands[i, :n_u], t_u=DT_CONTROL * np.arange(n_u))


def _model_gap(dynamics: str | Path, policy: Policy, suites: dict[str, SuiteRun]) -> dict[str, dict[str, float]]:
    """Per scenario of both suites, the means of :func:`pipeline.evaluate.model_gap.model_vs_sim` for the policy
    from both starts, and in distribution for ``MODEL_GAP_REFERENCES`` from the onset (the issue's closed-loop
    target: the model right for the controllers a policy is compared with)."""
    model = dyn_checkpoint.load(dynamics, "cpu")
    if model.cfg.h != policy.h:
        raise ValueError(f"the policy stacks h={policy.h} observations, the dynamics model h={model.cfg.h}")
    out = {}
    for r in suites.values():
        cases = [("policy", lambda n: rollout_act(policy), later) for later in MODEL_GAP_STARTS]
        if r.suite.name == IN_DIST.name:
            cases += [(c, lambda n, c=c: controller_act(make_controller(c)), 0) for c in MODEL_GAP_REFERENCES]
        for name, make_act, later in cases:
            rows = model_vs_sim(model, r.traces[name], make_act, model.cfg.h, after_onset_steps=later,
                                draws=MODEL_GAP_DRAWS if model.cfg.physics or model.cfg.latent else 1)
            for sc in r.suite.scenarios:
                reps = [rows[r.episode(sc, k)] for k in range(r.repetitions)]
                out[f"{r.suite.name}/{sc}/{name}/onset_{round(later * DT_CONTROL * 1000)}ms"] = {
                    k: statistics.fmean(x[k] for x in reps) for k in reps[0] if k != "onset_step"}
    return out


def _csv(rows: dict[str, dict[str, float]], fields: tuple[str, ...]) -> str:
    head = "scenario," + ",".join(fields)
    return "\n".join([head, *(f"{sc}," + ",".join(f"{g[k]:.4f}" for k in fields) for sc, g in rows.items())]) + "\n"


def decide_promotion(suites: dict[str, SuiteRun], cfg, reg: dict | None) -> dict:
    """The promotion decision (nothing is written): gate the evaluated version on every scenario of both suites,
    score it on the OOD suite against the current champion (:func:`pipeline.evaluate.promote.decide`)."""
    version = str(reg["version"]) if reg else "unregistered"
    candidate = {f"{name}/{sc}": row["policy"] for name, r in suites.items() for sc, row in r.results.items()}
    ood = [k for k in candidate if k.startswith(OUT_OF_DIST.name + "/")]
    champ = tracking.alias_version(REGISTERED_MODEL, "champion")
    champ_score = float(champ.tags[SCORE_TAG]) if champ and SCORE_TAG in champ.tags else None
    if champ and str(champ.version) == version:
        champ_score = None  # re-evaluating the champion: the gates decide whether it stays
    d = decide(candidate, tuple(candidate), champ_score, Gates(cfg.max_deviation_deg), score_on=ood)
    before = f"version {champ.version} ({champ_score})" if champ else "none"
    demoted = bool(champ and str(champ.version) == version and not d.promote)
    summary = (f"reinvbc-policy version {version}: {'promoted to champion' if d.promote else 'stays challenger'}"
               f"{' and loses champion' if demoted else ''} — OOD mean stopping efficiency {d.score:.3f}; champion "
               f"before: {before}" + "".join(f"\n- {r}" for r in d.reasons))
    if not reg:
        summary = ("an unregistered policy folder: the gates and the score are computed, the registry is not touched"
                   f" — OOD mean stopping efficiency {d.score:.3f}" + "".join(f"\n- {r}" for r in d.reasons))
        return {"version": None, "promoted": False, "score": d.score, "demoted": False, "champion_before": None,
                "reasons": list(d.reasons), "summary": summary}
    return {"version": int(version), "promoted": d.promote, "score": d.score, "demoted": demoted,
            "champion_before": int(champ.version) if champ else None, "reasons": list(d.reasons), "summary": summary}


def apply_promotion(decision: dict) -> None:
    """Write a decision to the registry: alias ``challenger``, score and verdict tags, ``champion`` when promoted
    (a champion that fails its re-evaluation loses the alias). Called after every output is written."""
    client = mlflow.MlflowClient()
    version = str(decision["version"])
    client.set_registered_model_alias(REGISTERED_MODEL, "challenger", version)
    client.set_model_version_tag(REGISTERED_MODEL, version, SCORE_TAG, f"{decision['score']:.6f}")
    client.set_model_version_tag(REGISTERED_MODEL, version, "promotion",
                                 "champion" if decision["promoted"] else "rejected")
    if decision["promoted"]:
        client.set_registered_model_alias(REGISTERED_MODEL, "champion", version)
    elif decision["demoted"]:
        client.delete_registered_model_alias(REGISTERED_MODEL, "champion")


def promotion(suites: dict[str, SuiteRun], cfg, reg: dict) -> dict:
    """Decide and apply at once (see :func:`decide_promotion`, :func:`apply_promotion`)."""
    decision = decide_promotion(suites, cfg, reg)
    apply_promotion(decision)
    return decision
