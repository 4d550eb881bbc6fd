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

``metrics/evaluate.json`` has the headline figures (:func:`pipeline.stages.headlines.evaluate`: promotion, the ABS
bar, per suite the policy against ``abs``, one number per study); every run's metrics are in ``results.json`` and
the tables. One MLflow run (``evaluate policy v<N> [<profile> <params digest>]``, with a description) with the
headline figures logged on the evaluated version's model (MLflow 3 links the run to it as an input, and shows the
figures on the model's page), the dynamics model as an input, every output as artefacts, and tags
``policy_version``, ``promotion`` (``champion`` or ``challenger``) and ``promotion_reason``. The evaluated version
gets alias ``challenger``, the same two tags, and ``champion`` only when :func:`pipeline.evaluate.promote.decide`
says so (:mod:`pipeline.stages.registry`). The version is the one registered with the policy's weights
(:func:`pipeline.stages.registry.registered`).
"""

from __future__ import annotations

import statistics
from pathlib import Path

import mlflow
import numpy as np
from tqdm import tqdm

from pipeline import recovery, run_names, tracking
from pipeline.canbus.build import decode_context
from pipeline.canbus.dbc import file_sha256
from pipeline.config import evaluate_config, load_params
from pipeline.contract import DT_CONTROL, OBS_CHANNELS
from pipeline.dynamics import checkpoint as dyn_checkpoint
from pipeline.dynamics.env import controller_act
from pipeline.evaluate.bar import Bar
from pipeline.evaluate.bar import markdown as bar_markdown
from pipeline.evaluate.gap import GAP_FIELDS, gap_markdown, platform_gap
from pipeline.evaluate.iteration import write_campaign
from pipeline.evaluate.model_gap import model_gap_markdown, model_vs_sim
from pipeline.evaluate.robustness import robustness_csv, robustness_markdown, robustness_rows
from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST, SuiteRun, run_suite
from pipeline.evaluate.tables import csv_text, markdown, read_paper, summarise
from pipeline.evaluate.variants import PLATFORMS, ROBUSTNESS, on_platform, platform
from pipeline.fileio import atomic_dir, atomic_path, check_apart, write_json, write_text
from pipeline.plots import braking_figure, suite_bars
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy, PolicyController, rollout_act
from pipeline.sim.controllers import make_controller
from pipeline.stages import headlines
from pipeline.stages.descriptions import evaluate_note
from pipeline.stages.progress import say
from pipeline.stages.promotion import PROMOTION_TAG, REASON_TAG, SCORE_TAG, apply_promotion, decide_promotion, promotion
from pipeline.stages.registry import dynamics_source, registered

__all__ = ["SCORE_TAG", "apply_promotion", "decide_promotion", "promotion", "run"]

CONTROLLERS = ("policy", "abs", "rule", "no_control")
PLOTTED = ("policy", "abs")  #: controllers with time-series plots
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
    if cfg.model_gap:
        say("evaluate", f"model-vs-car gap: every policy episode again in the learned model ({dynamics})")
    model_gap = _model_gap(dynamics, policy, suites) if cfg.model_gap else None

    tags = ({"policy_version": str(reg["version"]), "dataset_digest": reg.get("dataset_digest", "")}
            if reg else {"policy_version": "unregistered", "policy_dir": str(policy_dir)})
    tags |= run_names.profile_tag(params_path)
    section = params.get("evaluate", {})
    name = run_names.run_name("evaluate", f"policy v{reg['version']}" if reg else "unregistered policy", params_path,
                              section)
    say("evaluate", f"writing tables, plots{' and the campaign' if cfg.log_campaign else ''} to {out}")
    with tracking.stage_run("evaluate", {"evaluate": section}, tags=tags, name=name), \
            atomic_dir(out, marker="promotion.json") as tmp:
        if cfg.model_gap:
            tracking.link_model(dynamics_source(dynamics, file_sha256(Path(dynamics) / dyn_checkpoint.WEIGHTS))[1])
        _write_suites(tmp, suites, paper)
        the_bar = Bar(cfg.max_deviation_deg)
        verdict = the_bar.verdict(*(suites[n].results for n in (IN_DIST.name, OUT_OF_DIST.name)))
        write_text(tmp / "bar.md", "\n\n".join(f"## {n}\n\n" + bar_markdown(suites[n].results, CONTROLLERS, the_bar)
                                               for n in (IN_DIST.name, OUT_OF_DIST.name))
                   + f"\n\nThe ABS bar: {verdict}\n")
        if gap is not None:
            write_text(tmp / "reality_gap.md", gap_markdown(gap, paper))
            write_text(tmp / "reality_gap.csv", _csv(gap, ("speed_kmh", *GAP_FIELDS)))
        if model_gap is not None:
            write_text(tmp / "model_gap.md", model_gap_markdown(model_gap))
            write_text(tmp / "model_gap.csv", _csv(model_gap, tuple(next(iter(model_gap.values())))))
        if robust is not None:
            write_text(tmp / "robustness.md", robustness_markdown(robust))
            write_text(tmp / "robustness.csv", robustness_csv(robust))
        if cfg.log_campaign:
            db, smap, _, _ = decode_context(None, str(signals))
            (tmp / "campaign").mkdir()
            write_campaign(suites[IN_DIST.name], "policy", tmp / "campaign", db, smap, reg["version"] if reg else 0,
                           smap.dbc_path, cfg.log_format)
        write_json(tmp / "results.json", {name: r.results for name, r in suites.items()})
        decision = decide_promotion(suites, cfg, reg)
        write_json(tmp / "promotion.json", decision)
        write_text(tmp / "promotion.md", decision["summary"] + "\n")
        summary = headlines.evaluate(
            {n: (the_bar.rows(r.results), [statistics.fmean(m["stopping_efficiency"] for m in row["policy"])
                                       for row in r.results.values()]) for n, r in suites.items()},
            verdict, decision, gap, model_gap, robust)
        tracking.log_metrics(summary, model_id=reg.get("model_id") if reg else None)
        mlflow.set_tags({PROMOTION_TAG: decision["promotion"], REASON_TAG: decision["promotion_reason"]})
        mlflow.log_artifacts(str(tmp))
        tracking.describe(evaluate_note(decision, summary, out, metrics_path))
    write_json(metrics_path, summary)
    if reg:
        apply_promotion(decision)  # the registry changes only once every output is written
    return decision


def _write_suites(tmp: Path, suites: dict[str, SuiteRun], paper: dict) -> None:
    """Tables, bar charts, episode Parquet and time-series plots of the main suites."""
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
