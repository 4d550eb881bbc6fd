"""Stage ``train_policy``: discrete SAC inside the learned dynamics model (paper Algorithm 1), checked on the
simulated test car while it learns.

Outputs ``data/policy/`` — the policy the stage selects (``policy.pt`` + ``config.json``; ``policy.output``
says which: best by the ABS bar on the simulator check, best check score or best model return), the best by
model return (or, for ``output: model``, by check score) in ``by_model_return/`` (``by_sim_check/``),
``learning_curves.csv`` (every window of every seed), ``learning_curves.png`` (mean +- SE across seeds),
``checks.json``/``checks.md`` (the selected policy and the baselines scored in the simulator and in the model,
from the same starts) — and ``metrics/policy.json`` (the headline figures, :func:`pipeline.stages.headlines.policy`).
One MLflow run (``train_policy seeds 3,4 → v<N> [<profile> <params digest>]``, with a description; inputs: the
dataset and the dynamics model it trains in) with a nested run per seed (``train_policy seed 3 [...]``: the
training curves ``sac/``, ``episode/`` every few hundred updates, the checks ``car/``, ``model/`` every check
window; one after the other, or as Ray tasks on a cluster: ``--ray`` / ``REINVBC_RAY_ADDRESS``,
:mod:`pipeline.policy.seeds`), the selected policy as an MLflow pyfunc model registered as a new version of
``reinvbc-policy`` — unless a version with the same files exists (tags ``weights_sha256``, ``config_sha256``):
then the stage names that one — and the headline figures on that model. The outputs hold no run id or version:
the dynamics model is named by its weights' hash (``dynamics_sha256``), and ``evaluate`` finds the registered
version by the policy's (the same inputs and seeds give the same files; nothing downstream reruns). Progress
lines on stderr name the phases without a progress bar.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import mlflow
import torch

from pipeline import recovery, run_names, tracking
from pipeline.canbus.dbc import file_sha256
from pipeline.config import load_params, policy_config
from pipeline.dataset import dataset_digest, read_manifest
from pipeline.dynamics import checkpoint as dyn_checkpoint
from pipeline.dynamics.data import load_split
from pipeline.dynamics.env import ModelEnv, controller_act
from pipeline.fanout import ENV as RAY_ENV
from pipeline.fileio import atomic_dir, check_apart, write_json
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy, rollout_act
from pipeline.policy.check import SimCheck, target
from pipeline.policy.curves import CURVE_KEYS, plot_curves
from pipeline.policy.model_check import model_returns
from pipeline.policy.seeds import BY, BestTracker, SeedJob, Setting, forwarded_env, train_seed
from pipeline.policy.train import curve_every
from pipeline.sim.controllers import make_controller
from pipeline.stages import headlines
from pipeline.stages.descriptions import policy_note
from pipeline.stages.progress import say
from pipeline.stages.registry import REGISTERED_MODEL, dynamics_source, log_and_register, registered, version_model

__all__ = ["REGISTERED_MODEL", "BestTracker", "checks_table", "log_and_register", "registered", "run"]
STAGE = "train_policy"
BASELINES = ("rule", "no_control", "abs")
MODEL_CHECK_EPISODES = 256  #: model episodes per controller in the model-vs-simulator ranking


@recovery.claims("out", "metrics_path")
def run(params_path: str | Path = "params.yaml", decoded: str | Path = "data/decoded",
        dynamics: str | Path = "data/dynamics", out: str | Path = "data/policy",
        metrics_path: str | Path = "metrics/policy.json", ray: str | None = None) -> dict:
    """Train ``policy.seeds`` in the dynamics model, select, check, register; returns the stage's results.
    ``ray`` (default: ``$REINVBC_RAY_ADDRESS``): train the seeds on that Ray cluster, one task each."""
    ray = ray or os.environ.get(RAY_ENV) or None
    params = load_params(params_path)
    check_apart(metrics_path, [params_path, decoded, dynamics, out], "the metrics file")
    cfg = policy_config(params)
    torch.set_num_threads(cfg.threads)
    device = cfg.resolved_device()
    say(STAGE, f"loading the dynamics model ({dynamics}) and the training episodes ({decoded}), device {device}")
    model = dyn_checkpoint.load(dynamics, device)
    train_eps = load_split(decoded, "train")
    digest = dataset_digest(read_manifest(decoded))
    check = SimCheck.of(cfg)
    say(STAGE, f"{len(train_eps)} training episodes; checking {', '.join(BASELINES)} on the simulated car at "
               f"{cfg.check_speed_kmh:g} km/h (the references of every check window)")
    baselines = {name: check.baseline(name) for name in BASELINES}
    provenance = {"dataset_digest": digest, "dynamics_sha256": file_sha256(Path(dynamics) / dyn_checkpoint.WEIGHTS)}
    dyn_run, dyn_model = dynamics_source(dynamics, provenance["dynamics_sha256"])
    links = {**provenance, "dynamics_run_id": dyn_run}  # the version's tags (``reinvbc pull``'s provenance)
    section, seeds = params.get("policy", {}), ",".join(map(str, cfg.seeds))
    name = run_names.run_name(STAGE, f"seeds {seeds}", params_path, section)  # a seed's own run: "seed 3"
    profile = run_names.profile_tag(params_path)
    tags = {**provenance, "device": device, **profile}
    with tracking.stage_run(STAGE, {"policy": section}, tags=tags, name=name) as parent, \
            atomic_dir(out, marker=checkpoint.WEIGHTS) as tmp:
        dataset = tracking.log_dataset(decoded, context="training")
        tracking.link_model(dyn_model)
        job = SeedJob(str(params_path), str(decoded), str(dynamics), str(out), parent.info.run_id,
                      parent.info.experiment_id, baselines, {"stage": STAGE, **provenance, **profile}, device)
        setting = Setting.load(job, model, train_eps, check)
        trained = _train_seeds(job, setting, ray)
        rows = [row for seed_rows, _ in trained.values() for row in seed_rows]
        best = {seed: tracker for seed, (_, tracker) in trained.items()}
        chosen_seed = min(best, key=lambda s: best[s].score(cfg.output))
        chosen = best[chosen_seed]
        other = "sim" if cfg.output == "model" else "model"
        say(STAGE, f"selected seed {chosen_seed} at iteration {chosen.summary(cfg.output)['iteration']} (by "
                   f"{BY[cfg.output]}); checking it and {', '.join(BASELINES)} on the car and in the model "
                   f"({MODEL_CHECK_EPISODES} model episodes each)")
        extra = {**provenance, "seeds": list(cfg.seeds), "seed": chosen_seed, "selected_by": cfg.output,
                 "steering_ratio": cfg.steering_ratio, "wheelbase_m": cfg.wheelbase_m}
        checkpoint.save(chosen.policy(cfg.output), tmp, cfg.sac.hidden,
                        {**extra, **chosen.summary(cfg.output)})
        checkpoint.save(chosen.policy(other), tmp / f"by_{BY[other]}",
                        cfg.sac.hidden, {**extra, "selected_by": other, **chosen.summary(other)})
        _write_rows(tmp / "learning_curves.csv", rows)
        plot_curves(rows, tmp / "learning_curves.png", baselines)
        final = checkpoint.load(tmp)
        scores = {name: setting.with_bar(rec) for name, rec in {**baselines, "policy": check.policy(final)}.items()}
        scores["policy"] |= target(scores)
        env = ModelEnv(model, train_eps, model.cfg.h, MODEL_CHECK_EPISODES, cfg.train.h_max, seed=0, device=device,
                       braking_starts=True)
        for name, act in _actors(final).items():
            scores[name] = scores[name] | model_returns(env, act, cfg.steering_ratio, cfg.wheelbase_m)
        write_json(tmp / "checks.json", scores)
        (tmp / "checks.md").write_text(checks_table(scores))
        result = {f"{c}.{k}": v for c, res in scores.items() for k, v in res.items()}
        result |= {"policy.iteration": chosen.summary(cfg.output)["iteration"]}
        for f in ("learning_curves.csv", "learning_curves.png", "checks.json", "checks.md", "config.json"):
            mlflow.log_artifact(str(tmp / f))
        digests = checkpoint.digests(tmp)
        same = tracking.find_version(REGISTERED_MODEL, digests)  # these very files, registered by an earlier run
        say(STAGE, f"the same files as {REGISTERED_MODEL} version {same.version}: not registered again" if same else
                   f"logging the policy to MLflow and registering it as a new version of {REGISTERED_MODEL}")
        version = int(same.version) if same else log_and_register(
            tmp, final, {**links, "selected_by": cfg.output, "train_policy_run_id": parent.info.run_id})
        mlflow.set_tags({**digests, "registered_version": str(version),
                         "registered_by_run": same.run_id if same else parent.info.run_id})
        result["policy.registered_version"] = float(version)
        summary = headlines.policy(result)
        mv = mlflow.MlflowClient().get_model_version(REGISTERED_MODEL, str(version))
        tracking.log_metrics(summary, model_id=version_model(mv), dataset=dataset)
        tracking.describe(policy_note(result, cfg, chosen_seed, version, bool(same), out, metrics_path, digest))
        mlflow.MlflowClient().update_run(parent.info.run_id, name=run_names.run_name(
            STAGE, f"seeds {seeds} → v{version}", params_path, section))  # what it produced, once known
    write_json(metrics_path, summary)
    return result


def _train_seeds(job: SeedJob, setting: Setting, ray: str | None) -> dict[int, tuple[list[dict], BestTracker]]:
    """Every seed of ``policy.seeds``: here one after the other, or on the Ray cluster at ``ray`` as one task each
    (each task loads the inputs itself and logs its run where the stage logs); a seed that fails fails the stage."""
    cfg = setting.cfg
    every = curve_every(cfg.train)
    if not ray:
        out = {}
        for n, seed in enumerate(cfg.seeds, 1):
            say(STAGE, f"seed {seed} ({n} of {len(cfg.seeds)}): {cfg.train.iterations} iterations, curve points "
                       f"every {every}, checks every {cfg.train.eval_every}")
            out[seed] = train_seed(job, seed, setting)
        return out
    from pipeline.fanout import Failed, fan_out

    say(STAGE, f"seeds {', '.join(map(str, cfg.seeds))} on the Ray cluster at {ray}, one task each: "
               f"{cfg.train.iterations} iterations, curve points every {every}, checks every {cfg.train.eval_every}")
    done = fan_out(train_seed, [(job, seed) for seed in cfg.seeds], ray, desc="seeds", env=forwarded_env(),
                   num_cpus=cfg.threads)
    failed = [f"seed {r.item[1]}: {r.error}" for r in done if isinstance(r, Failed)]
    if failed:
        raise RuntimeError("train_policy on Ray: " + "; ".join(failed))
    return dict(zip(cfg.seeds, done, strict=True))


def _actors(policy: Policy) -> dict:
    """The baselines and ``policy`` as functions of the model's windows, for :func:`model_returns`."""
    acts = {name: controller_act(make_controller(name)) for name in BASELINES}
    acts["policy"] = rollout_act(policy)
    return acts


def checks_table(scores: dict[str, dict[str, float]]) -> str:
    """Markdown: each controller's simulator check (40 km/h, in-distribution) next to its return in the model."""
    cols = [("sim.distance_high", "distance high (m)"), ("sim.distance_low", "distance low (m)"),
            ("sim.distance_split", "distance split (m)"), ("sim.deviation_max", "max deviation (deg)"),
            ("sim.lockup_share", "lock-up share"), ("sim.score", "sim score"), ("sim.bar", "ABS bar (< 1.05)"),
            ("sim.return", "sim return"),
            ("model.total", "model return"),
            ("model.slip", "model slip term"), ("model.length", "model episode steps")]
    out = ["| controller | " + " | ".join(c[1] for c in cols) + " |", "|---|" + "---|" * len(cols)]
    for name, res in scores.items():
        out.append(f"| {name} | " + " | ".join(f"{res.get(k, float('nan')):.3g}" for k, _ in cols) + " |")
    if "target.met" in scores.get("policy", {}):
        pol = scores["policy"]
        verdict = ", ".join(f"{s} {'yes' if pol[f'target.{s}'] else 'no'} ({pol[f'target.margin_{s}']:+.2f} m)"
                            for s in (k.removeprefix("target.margin_") for k in pol if k.startswith("target.margin_")))
        out.append(f"\nShorter than both rule and no_control (the target): {verdict}.")
    return "\n".join(out) + "\n"


def _write_rows(path: Path, rows: list[dict]) -> None:
    keys = ["seed", "iteration", *[k for k in CURVE_KEYS if any(k in r for r in rows)]]
    keys += sorted({k for r in rows for k in r} - set(keys))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, keys, restval="")
        w.writeheader()
        w.writerows(rows)
