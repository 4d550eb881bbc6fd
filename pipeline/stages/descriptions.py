"""The descriptions of the stages' MLflow runs (tag ``mlflow.note.content``, the run page's "Description"): what
the run did, its verdict in a sentence, and where its outputs are."""

from __future__ import annotations

import math

from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST
from pipeline.stages.registry import REGISTERED_MODEL

#: ``policy.output`` -> what selected the written policy
SELECTED_BY = {"sim": "the check score on the car", "bar": "the ABS bar on the car", "model": "the model return"}


def seed_note(cfg, seed: int, every: int, out) -> str:
    """A seed's nested run's description: what its curves are and how often they were logged."""
    return (f"SAC seed {seed} in the learned model, {cfg.train.iterations} iterations of {cfg.train.envs} episodes: "
            f"training curves every {every} iterations (`sac/`, and `episode/`: the training episodes in the model), "
            f"checks every {cfg.train.eval_every} (`car/`: the simulated car at {cfg.check_speed_kmh:g} km/h, "
            f"`model/`: the deterministic return from fixed starts). Every check window: `{out}/learning_curves.csv`.")


def policy_note(result: dict, cfg, seed: int, version: int, reused: bool, out, metrics_path, digest: str) -> str:
    """The parent run's description: what was trained, what was selected, how it does on the car, where it is."""
    dist = ", ".join(f"{k.removeprefix('policy.sim.distance_')} {v:.2f} m (abs "
                     f"{result.get('abs.sim.' + k.removeprefix('policy.sim.'), math.nan):.2f})"
                     for k, v in result.items() if k.startswith("policy.sim.distance_"))
    return (f"Discrete SAC in the learned dynamics model, dataset `{digest[:16]}`, seeds "
            f"{', '.join(map(str, cfg.seeds))}: selected seed {seed} at iteration {int(result['policy.iteration'])} "
            f"(by {SELECTED_BY[cfg.output]}). On the simulated car at {cfg.check_speed_kmh:g} km/h: {dist}; ABS bar "
            f"{result['policy.sim.bar']:.3f} (met below 1.05), lock-up share {result['policy.sim.lockup_share']:.2f}. "
            f"{'The same files as' if reused else 'Registered as'} {REGISTERED_MODEL} version {version}. Outputs in "
            f"`{out}` (`policy.pt`, `checks.md`, `learning_curves.csv`/`.png`); headline figures in `{metrics_path}`; "
            "the training curves in the nested runs `train_policy seed N`.")



def evaluate_note(decision: dict, summary: dict[str, float], out, metrics_path) -> str:
    """The run's description: which version, the verdict and its reason, the headline figures, where it all is."""
    who = (f"{REGISTERED_MODEL} version {decision['version']}" if decision["version"] is not None
           else "an unregistered policy folder")
    suites = "; ".join(f"{n.replace('_', '-')}: distance {summary[f'{n}.policy.distance_vs_abs_mean']:.3f} x abs "
                       f"on average, {summary[f'{n}.policy.lockup_runs']:.0f} runs with a lock-up"
                       for n in (IN_DIST.name, OUT_OF_DIST.name))
    return (f"Evaluated {who} against abs, rule and no_control on the simulated car ({suites}). Promotion: "
            f"**{decision['promotion']}** — {decision['promotion_reason']}. Tables, plots, episodes and the campaign "
            f"in `{out}` (and as artefacts); every run's metrics in `{out}/results.json`; headline figures in "
            f"`{metrics_path}`.")
