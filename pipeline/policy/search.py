"""A small search over SAC settings on Ray Tune, each trial one MLflow run (``bench/sac_search.py``).

A trial trains SAC in the learned dynamics model (the stage's recipe: ``params.yaml``'s ``policy`` section, the
dataset's training split, the model of ``dynamics``) with the trial's settings in place of the section's, and
reports each check window's figures to Tune: the ABS bar on the simulated car (``sim_bar``, lower is better: the
stage's ``policy.output: bar`` criterion), the check score and the model return. Tune runs the grid on the Ray
cluster (one CPU a trial) and keeps the best window of each trial; ``MLflowLoggerCallback`` logs every trial as a
run of experiment ``reinvbc-search`` in the project's store (the embedded one, or the team's server), with its
settings as parameters and each window's figures as metrics.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any

SPACE: dict[str, list[Any]] = {"lr": [1e-4, 3e-4, 1e-3], "target_entropy_fraction": [0.1, 0.3]}  #: the default grid
EXPERIMENT = "reinvbc-search"  #: the MLflow experiment of the trials
METRIC = "sim_bar"  #: what the search minimises


def trial(config: dict[str, Any], params_path: str, decoded: str, dynamics: str, iterations: int, eval_every: int,
          seed: int) -> None:
    """One Tune trial: SAC with ``config``'s settings (SAC's or the roll-out schedule's keys), reporting each
    check window's figures (``tune.report``)."""
    import torch
    from ray import tune

    from pipeline.config import load_params, policy_config
    from pipeline.dynamics.env import ModelEnv
    from pipeline.policy.act import Policy
    from pipeline.policy.seeds import SeedJob, Setting
    from pipeline.policy.train import train_policy

    params = load_params(params_path)
    params["policy"] = {**params.get("policy", {}), **config, "iterations": iterations, "eval_every": eval_every}
    cfg = policy_config(params)  # the trial's settings validated like the stage's
    torch.set_num_threads(1)
    probe = SeedJob(params_path, decoded, dynamics, "", "", "", {}, {}, "cpu")
    setting = Setting.load(probe)
    setting = dataclasses.replace(setting, cfg=cfg, baselines={"abs": setting.check.baseline("abs")})
    norm = {"obs_mean": setting.model.obs_mean, "obs_std": setting.model.obs_std}
    env = ModelEnv(setting.model, setting.train_eps, setting.model.cfg.h, cfg.train.envs, cfg.train.h_max,
                   sample=cfg.model_sample, seed=seed, braking_starts=True)

    def log(iteration: int, rec: dict[str, float], policy: Policy) -> None:
        tune.report({METRIC: rec["sim.bar"], "sim_score": rec["sim.score"], "model_total": rec["model.total"],
                     "iteration": iteration})

    train_policy(env, norm, cfg.steering_ratio, cfg.wheelbase_m, dataclasses.replace(cfg.train, seed=seed), cfg.sac,
                 evaluate=setting.evaluate, log=log, progress=False, recorded=setting.train_eps)


def search(address: str, storage: str | Path, params_path: str = "params.yaml", decoded: str = "data/decoded",
           dynamics: str = "data/dynamics", space: dict[str, list[Any]] | None = None, iterations: int = 1000,
           eval_every: int = 250, seed: int = 3):
    """Run the grid ``space`` (default :data:`SPACE`) on the Ray cluster at ``address``; Tune's state in
    ``storage``; every trial logged to MLflow. Returns Tune's table of trials (one row each: its settings under
    ``config/``, its last and best figures), best first."""
    from ray import tune
    from ray.air.integrations.mlflow import MLflowLoggerCallback

    from pipeline import tracking
    from pipeline.fanout import connect

    tracking.configure_experiment(EXPERIMENT)  # its artefact location: the project's (or the server's)
    import mlflow

    uri = mlflow.get_tracking_uri()
    own = connect(address)
    try:
        run = functools.partial(trial, params_path=str(Path(params_path).resolve()),
                                decoded=str(Path(decoded).resolve()), dynamics=str(Path(dynamics).resolve()),
                                iterations=iterations, eval_every=eval_every, seed=seed)
        tuner = tune.Tuner(
            tune.with_resources(run, {"cpu": 1}),
            param_space={k: tune.grid_search(list(v)) for k, v in (space or SPACE).items()},
            tune_config=tune.TuneConfig(metric=METRIC, mode="min"),
            run_config=tune.RunConfig(name="sac_search", storage_path=str(Path(storage).resolve()), verbose=0,
                                      callbacks=[MLflowLoggerCallback(tracking_uri=uri, experiment_name=EXPERIMENT,
                                                                      save_artifact=False)]))
        results = tuner.fit()
        errors = [str(r.error).splitlines()[0] for r in results if r.error]
        if errors:
            raise RuntimeError(f"{len(errors)} trial(s) failed: {errors[0]}")
        table = results.get_dataframe(filter_metric=METRIC, filter_mode="min")
        return table.sort_values(METRIC).reset_index(drop=True)
    finally:
        if own:
            import ray

            ray.shutdown()
