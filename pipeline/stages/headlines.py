"""The headline figures of each stage: what ``metrics/<stage>.json`` holds (``dvc metrics show``/``diff`` across
iterations) and what the stage logs to MLflow as single values — at most :data:`MAX_KEYS` per stage, each a
number a person compares between two iterations. Everything else stays in the stage's own files (``data/...``:
``validation.json``, ``checks.json``, ``results.json`` and the tables) and, as artefacts, in its MLflow run.

Keys are the project's dotted keys (MLflow names: :mod:`pipeline.metric_names`).
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence

MAX_KEYS = 25
#: train_dynamics: every model's normalised RMSE of the full validation roll-outs; causal_gru's speed errors
DYNAMICS = "normalised_rmse@full"
DYNAMICS_OURS = ("final_speed_error_kmh", "stop_time_error_s")
#: causal_gru's closed loop from the brake onset, per surface: the rule's mean ax in the model (its stop time, the
#: recordings and the draws' 10-90 % range: ``validation.json``)
CLOSED_LOOP = ("ax_model",)
#: and against the recordings of each deterministic controller: distance ratio per controller and surface, the error
CHECK = "closed_loop_check"
#: train_policy: the selected policy's check on the car (``sim.``) and return in the model (``model.``)
POLICY = ("sim.distance_high", "sim.distance_low", "sim.distance_split", "sim.deviation_max", "sim.lockup_share",
          "sim.score", "sim.bar", "sim.return", "model.total")
REFERENCE = "abs"  #: the baseline whose check distances stand beside the policy's


def _checked(out: dict[str, float]) -> dict[str, float]:
    if len(out) > MAX_KEYS:
        raise ValueError(f"{len(out)} headline figures, more than {MAX_KEYS}: {', '.join(sorted(out))}")
    return out


def dynamics(results: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """From ``validation.json`` (model -> metric): each model's normalised RMSE over the full roll-out,
    ``causal_gru``'s final-speed and stop-time errors, its closed loop from the brake onset per surface, and its
    closed-loop check against the recordings (distance ratio per controller and surface, the error that
    ``dynamics.select: closed_loop`` picks by; per channel group and horizon: ``validation.json``)."""
    out = {f"{m}.{DYNAMICS}": r[DYNAMICS] for m, r in results.items() if DYNAMICS in r}
    ours = results.get("causal_gru", {})
    out |= {f"causal_gru.{k}": ours[k] for k in DYNAMICS_OURS if k in ours}
    out |= {f"causal_gru.{k}": v for k, v in ours.items()
            if k.startswith("closed_loop.") and k.rsplit(".", 1)[1] in CLOSED_LOOP}
    out |= {f"causal_gru.{k}": v for k, v in ours.items()
            if k.startswith(f"{CHECK}.") and (k.endswith(".distance_ratio") or k == f"{CHECK}.error")}
    return _checked(out)


def policy(result: Mapping[str, float]) -> dict[str, float]:
    """From the train_policy result (``<controller>.<metric>``): the selected policy's check and model return,
    its target (per surface: met, margin in m; all met), the window it was taken from and its registered version;
    ``abs``'s check distances beside them."""
    keep = {f"policy.{k}" for k in POLICY} | {"policy.iteration", "policy.registered_version"}
    out = {k: v for k, v in result.items()
           if k in keep or k.startswith(("policy.target.", f"{REFERENCE}.sim.distance_"))}
    return _checked(out)


def _suite(rows: Sequence[Mapping], efficiency: Sequence[float]) -> dict[str, float]:
    """One suite's figures from :meth:`pipeline.evaluate.bar.Bar.rows` and the policy's mean efficiencies."""
    ratios = [r["ratio"] for r in rows]
    return {"policy.distance_vs_abs_mean": statistics.fmean(ratios), "policy.distance_vs_abs_worst": max(ratios),
            "policy.within_bar": float(sum(bool(r["within"]) for r in rows)),
            "policy.lockup_runs": float(sum(r["lockups"] for r in rows)),
            "policy.deviation_max_deg": max(r["deviation_max_deg"] for r in rows),
            "policy.efficiency_mean": statistics.fmean(efficiency)}


def evaluate(suites: Mapping[str, tuple[Sequence[Mapping], Sequence[float]]], verdict: Mapping[str, object],
             decision: Mapping[str, object], gap: Mapping[str, Mapping[str, float]] | None = None,
             model_gap: Mapping[str, Mapping[str, float]] | None = None,
             robust: Sequence[Mapping[str, float]] | None = None) -> dict[str, float]:
    """The evaluation's figures: promotion score and verdict, the ABS bar's parts, per suite the policy against
    ``abs`` (mean and worst distance ratio, scenarios within the bar, runs with a lock-up, worst deviation, mean
    stopping efficiency), and one number per study (mean absolute track-minus-rig distance gap of the policy,
    mean absolute model-minus-car distance gap of the policy from the onset, worst and mean robustness ratio).

    ``suites``: suite name -> (``Bar.rows`` of it, the policy's mean efficiency per scenario)."""
    out = {"promotion.score": float(decision["score"]), "promotion.promoted": float(bool(decision["promoted"]))}
    out |= {f"bar.{k}": float(bool(v)) for k, v in verdict.items()}
    for name, (rows, eff) in suites.items():
        out |= {f"{name}.{k}": v for k, v in _suite(rows, eff).items()}
    if gap:
        out["reality_gap.distance_gap_m_mean_abs"] = statistics.fmean(abs(g["distance_gap_m"]) for g in gap.values())
    if model_gap:
        own = [g["distance_gap_m"] for k, g in model_gap.items() if k.endswith("/policy/onset_0ms")]
        if own:
            out["model_gap.policy_distance_gap_m_mean_abs"] = statistics.fmean(abs(x) for x in own)
    if robust:
        ratios = [r["distance_ratio"] for r in robust]
        out |= {"robustness.distance_ratio_worst": max(ratios), "robustness.distance_ratio_mean":
                statistics.fmean(ratios)}
    return _checked(out)
