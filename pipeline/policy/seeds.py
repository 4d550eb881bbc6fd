"""One seed of ``train_policy``'s SAC training as a unit of work: run in the stage's process, one seed after the
other (the default), or as Ray tasks, one per seed, on a cluster (``REINVBC_RAY_ADDRESS``, :mod:`pipeline.fanout`).

A seed is an MLflow run nested in the stage's run (``train_policy seed 3 [...]``: the training curves every few
hundred updates, the checks every check window) and a :class:`BestTracker` of the best policies it checked. A Ray
task gets a :class:`SeedJob` (paths and values only), rebuilds the dynamics model, the training episodes and the
checks from them exactly as the stage does (:meth:`Setting.load`), and returns its curve rows and tracker.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from pipeline.config import PolicyConfig, load_params, policy_config
from pipeline.dynamics import checkpoint as dyn_checkpoint
from pipeline.dynamics.data import load_split
from pipeline.dynamics.env import ModelEnv
from pipeline.policy.act import Policy, rollout_act
from pipeline.policy.check import SimCheck, bar_score
from pipeline.policy.model_check import model_returns
from pipeline.policy.train import curve_every, train_policy

CHECKS = ("sim.", "model.")  #: a check window's keys from ``evaluate`` (the rest of its record: the curves')
#: fixed model start windows on which every window's deterministic policy is scored (``model.*`` in the curves):
#: the "best by model return" criterion
MODEL_WINDOW_EPISODES = 128
#: the check (``check.bar_score``), best model return from the fixed starts
BY = {"sim": "sim_check", "bar": "abs_bar", "model": "model_return"}


@dataclass(frozen=True)
class SeedJob:
    """What a seed's training needs, as paths and values: the stage's inputs, its MLflow run, the baselines'
    checks (computed once by the stage), the tags of every seed's run, the device and the run names' parts."""

    params_path: str
    decoded: str
    dynamics: str
    out: str
    parent_run_id: str
    experiment_id: str
    baselines: dict[str, dict[str, float]]
    tags: dict[str, str]
    device: str = "cpu"


@dataclass
class Setting:
    """What every seed trains and is checked with, loaded once per process."""

    cfg: PolicyConfig
    model: Any
    train_eps: Any
    check: SimCheck
    window_env: ModelEnv
    baselines: dict[str, dict[str, float]]

    @classmethod
    def load(cls, job: SeedJob, model=None, train_eps=None, check: SimCheck | None = None) -> Setting:
        """Load what ``job`` names (the parts given are used as they are: the stage has them loaded already)."""
        cfg = policy_config(load_params(job.params_path))
        model = model if model is not None else dyn_checkpoint.load(job.dynamics, job.device)
        train_eps = train_eps if train_eps is not None else load_split(job.decoded, "train")
        # the same starts for every window and seed; an env of its own, so that scoring leaves training's draws alone
        window_env = ModelEnv(model, train_eps, model.cfg.h, MODEL_WINDOW_EPISODES, cfg.train.h_max, seed=0,
                              device=job.device, braking_starts=True)
        return cls(cfg, model, train_eps, check or SimCheck.of(cfg), window_env, job.baselines)

    def with_bar(self, rec: dict[str, float]) -> dict[str, float]:
        """A check's record with its ABS bar score against ``abs``'s check (``sim.bar``)."""
        return rec | {"sim.bar": bar_score(rec, self.baselines["abs"])}

    def evaluate(self, policy: Policy) -> dict[str, float]:
        """A window's checks of the current policy, deterministic: the simulated car, and the model from fixed
        starts (the training episodes' ``return`` mixes the exploring policies of several windows)."""
        return self.with_bar(self.check.policy(policy)) | model_returns(
            self.window_env, rollout_act(policy), self.cfg.steering_ratio, self.cfg.wheelbase_m)


def train_seed(job: SeedJob, seed: int, setting: Setting | None = None,
               names: Callable[[int], tuple[str, str]] | None = None) -> tuple[list[dict], BestTracker]:
    """Train seed ``seed`` as an MLflow run nested in ``job.parent_run_id``; returns its curve rows (``seed``
    first) and its tracker. ``setting``: what :meth:`Setting.load` gives (loaded here when None, as in a Ray
    task); ``names``: the seed's run name and description (default: the stage's)."""
    from pipeline import tracking

    setting = setting or Setting.load(job)
    cfg = setting.cfg
    torch.set_num_threads(cfg.threads)
    tracking.configure()
    name, note = (names or _names(job))(seed)
    norm = {"obs_mean": setting.model.obs_mean, "obs_std": setting.model.obs_std}
    with tracking.child_run(name, job.parent_run_id, job.experiment_id, {**job.tags, "seed": str(seed)}, note):
        env = ModelEnv(setting.model, setting.train_eps, setting.model.cfg.h, cfg.train.envs, cfg.train.h_max,
                       sample=cfg.model_sample, seed=seed, device=job.device, braking_starts=True)
        tracker = BestTracker()

        def log(iteration: int, rec: dict[str, float], policy: Policy) -> None:
            tracking.log_metrics({k: v for k, v in rec.items() if k.startswith(CHECKS)}, step=iteration)
            tracker.update(iteration, rec, policy)

        def curve(iteration: int, point: dict[str, float]) -> None:
            tracking.log_metrics(point, step=iteration)

        _, records = train_policy(env, norm, cfg.steering_ratio, cfg.wheelbase_m,
                                  dataclasses.replace(cfg.train, seed=seed), cfg.sac, evaluate=setting.evaluate,
                                  log=log, recorded=setting.train_eps, curve=curve)
    return [{"seed": seed, **r} for r in records], tracker


def _names(job: SeedJob) -> Callable[[int], tuple[str, str]]:
    """The stage's run name and description of a seed."""
    from pipeline import run_names
    from pipeline.stages.descriptions import seed_note

    cfg = policy_config(params := load_params(job.params_path))
    section = params.get("policy", {})
    return lambda seed: (run_names.run_name("train_policy", f"seed {seed}", job.params_path, section),
                         seed_note(cfg, seed, curve_every(cfg.train), job.out))


def forwarded_env() -> dict[str, str]:
    """The variables a seed's Ray task needs from the stage's process to log where the stage logs."""
    return {k: os.environ[k] for k in ("REINVBC_HOME", "MLFLOW_TRACKING_URI") if os.environ.get(k)}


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


