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
window), the selected policy as an MLflow pyfunc model registered as a new version of ``reinvbc-policy`` — unless
a version with the same files exists (tags ``weights_sha256``, ``config_sha256``): then the stage names that one —
and the headline figures on that model. The outputs hold no run id or version: the dynamics model is named by its
weights' hash (``dynamics_sha256``), and ``evaluate`` finds the registered version by the policy's (the same inputs
and seeds give the same files; nothing downstream reruns). Progress lines on stderr name the phases without a
progress bar.
"""

from __future__ import annotations

import csv
import dataclasses
import math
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
from pipeline.fileio import atomic_dir, check_apart, write_json
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy, rollout_act
from pipeline.policy.check import SimCheck, bar_score, target
from pipeline.policy.curves import CURVE_KEYS, plot_curves
from pipeline.policy.model_check import model_returns
from pipeline.policy.train import curve_every, train_policy
from pipeline.sim.controllers import make_controller
from pipeline.stages import headlines
from pipeline.stages.descriptions import policy_note, seed_note
from pipeline.stages.progress import say
from pipeline.stages.registry import REGISTERED_MODEL, dynamics_source, log_and_register, registered, version_model

__all__ = ["REGISTERED_MODEL", "BestTracker", "checks_table", "log_and_register", "registered", "run"]
STAGE = "train_policy"
CHECKS = ("sim.", "model.")  #: a check window's keys from ``evaluate`` (the rest of its record: the curves')
BASELINES = ("rule", "no_control", "abs")
MODEL_CHECK_EPISODES = 256  #: model episodes per controller in the model-vs-simulator ranking
#: fixed model start windows on which every window's deterministic policy is scored (``model.*`` in the curves):
#: the "best by model return" criterion
MODEL_WINDOW_EPISODES = 128
#: ``policy.output`` -> the folder of the other kept policy: best simulator check score, best by the ABS bar on
#: the check (``check.bar_score``), best model return from the fixed starts
BY = {"sim": "sim_check", "bar": "abs_bar", "model": "model_return"}


@recovery.claims("out", "metrics_path")
def run(params_path: str | Path = "params.yaml", decoded: str | Path = "data/decoded",
        dynamics: str | Path = "data/dynamics", out: str | Path = "data/policy",
        metrics_path: str | Path = "metrics/policy.json") -> dict:
    params = load_params(params_path)
    check_apart(metrics_path, [params_path, decoded, dynamics, out], "the metrics file")
    cfg = policy_config(params)
    torch.set_num_threads(cfg.threads)
    device = cfg.resolved_device()
    say(STAGE, f"loading the dynamics model ({dynamics}) and the training episodes ({decoded}), device {device}")
    model = dyn_checkpoint.load(dynamics, device)
    train_eps = load_split(decoded, "train")
    digest = dataset_digest(read_manifest(decoded))
    norm = {"obs_mean": model.obs_mean, "obs_std": model.obs_std}
    check = SimCheck.of(cfg)
    say(STAGE, f"{len(train_eps)} training episodes; checking {', '.join(BASELINES)} on the simulated car at "
               f"{cfg.check_speed_kmh:g} km/h (the references of every check window)")
    baselines = {name: check.baseline(name) for name in BASELINES}
    provenance = {"dataset_digest": digest, "dynamics_sha256": file_sha256(Path(dynamics) / dyn_checkpoint.WEIGHTS)}
    dyn_run, dyn_model = dynamics_source(dynamics, provenance["dynamics_sha256"])
    links = {**provenance, "dynamics_run_id": dyn_run}  # the version's tags (``reinvbc pull``'s provenance)
    # the same starts for every window and seed; an env of its own, so that scoring leaves training's draws alone
    window_env = ModelEnv(model, train_eps, model.cfg.h, MODEL_WINDOW_EPISODES, cfg.train.h_max, seed=0,
                          device=device, braking_starts=True)

    def with_bar(rec: dict[str, float]) -> dict[str, float]:
        """A check's record with its ABS bar score against ``abs``'s check (``sim.bar``)."""
        return rec | {"sim.bar": bar_score(rec, baselines["abs"])}

    def evaluate(policy: Policy) -> dict[str, float]:
        """A window's checks of the current policy, deterministic: the simulated car, and the model from fixed
        starts (the training episodes' ``return`` mixes the exploring policies of several windows)."""
        return with_bar(check.policy(policy)) | model_returns(window_env, rollout_act(policy), cfg.steering_ratio,
                                                              cfg.wheelbase_m)

    section, every, seeds = params.get("policy", {}), curve_every(cfg.train), ",".join(map(str, cfg.seeds))
    name = run_names.run_name(STAGE, f"seeds {seeds}", params_path, section)  # a seed's own run: "seed 3"
    profile = run_names.profile_tag(params_path)
    tags = {**provenance, "device": device, **profile}
    with tracking.stage_run(STAGE, {"policy": section}, tags=tags, name=name) as parent, \
            atomic_dir(out, marker=checkpoint.WEIGHTS) as tmp:
        dataset = tracking.log_dataset(decoded, context="training")
        tracking.link_model(dyn_model)
        rows, best = [], {}
        for n, seed in enumerate(cfg.seeds, 1):
            say(STAGE, f"seed {seed} ({n} of {len(cfg.seeds)}): {cfg.train.iterations} iterations, curve points "
                       f"every {every}, checks every {cfg.train.eval_every}")
            with tracking.nested_run(run_names.run_name(STAGE, f"seed {seed}", params_path, section), parent,
                                     {"stage": STAGE, "seed": str(seed), **provenance, **profile},
                                     description=seed_note(cfg, seed, every, out)):
                env = ModelEnv(model, train_eps, model.cfg.h, cfg.train.envs, cfg.train.h_max, sample=cfg.model_sample,
                               seed=seed, device=device, braking_starts=True)
                tracker = BestTracker()

                def log(iteration: int, rec: dict[str, float], policy: Policy, tracker=tracker) -> None:
                    tracking.log_metrics({k: v for k, v in rec.items() if k.startswith(CHECKS)}, step=iteration)
                    tracker.update(iteration, rec, policy)

                def curve(iteration: int, point: dict[str, float]) -> None:
                    tracking.log_metrics(point, step=iteration)

                _, records = train_policy(env, norm, cfg.steering_ratio, cfg.wheelbase_m,
                                          dataclasses.replace(cfg.train, seed=seed), cfg.sac,
                                          evaluate=evaluate, log=log, recorded=train_eps, curve=curve)
                rows += [{"seed": seed, **r} for r in records]
                best[seed] = tracker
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
        scores = {name: with_bar(rec) for name, rec in {**baselines, "policy": check.policy(final)}.items()}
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


class BestTracker:
    """Keeps the best actor by simulator score and by the ABS bar on the check (lower), and by model return from
    the fixed starts (higher), while a seed trains."""

    def __init__(self) -> None:
        self.best: dict[str, tuple[float, dict, Policy | None]] = {k: (math.inf, {}, None) for k in BY}

    def update(self, iteration: int, rec: dict[str, float], policy: Policy) -> None:
        """Take a window's record; keep a frozen copy of ``policy`` when it is the best by either criterion."""
        keys = {"sim": rec["sim.score"], "bar": rec["sim.bar"], "model": -rec["model.total"]}
        for which, score in keys.items():
            if score < self.best[which][0]:
                summary = {"iteration": iteration, "model_return": rec["model.total"], "sim_score": rec["sim.score"],
                           "sim_bar": rec["sim.bar"]}
                self.best[which] = (score, summary, policy.frozen())

    def score(self, which: str) -> float:
        return self.best[which][0]

    def policy(self, which: str) -> Policy:
        pol = self.best[which][2]
        if pol is None:
            raise RuntimeError(f"no policy was ever checked ({which}); is policy.eval_every > iterations?")
        return pol

    def summary(self, which: str) -> dict:
        return self.best[which][1]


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
