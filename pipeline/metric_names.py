"""MLflow metric names: the project's dotted keys, grouped with ``/`` as the MLflow 3 UI groups a run's charts.

The UI puts every metric whose name has a ``/`` into the section named by its first segment (``sac/alpha`` in
section ``sac``), so a run's page shows one section per concern. Dicts, CSV columns (``learning_curves.csv``,
which ``dvc.yaml``'s plots read) and ``metrics/*.json`` keep the dotted keys; only MLflow sees these names, and
:func:`pipeline.tracking.log_metrics` is the one place that maps them. The rule, in order:

1. ``@`` becomes ``_at_`` (MLflow refuses ``@``): ``speed.rmse@full`` -> ``speed/rmse_at_full``;
2. every ``.`` becomes ``/``, and the segment ``sim`` becomes ``car`` (the check runs on the simulated test car,
   not in the learned model): ``sim.distance_high`` -> ``car/distance_high``, ``policy.sim.bar`` ->
   ``policy/car/bar``;
3. a key without a dot gets the group :data:`BARE` gives it (``critic_loss`` -> ``sac/critic_loss``,
   ``return`` -> ``episode/return``, ``reward_slip`` -> ``episode/reward_slip``), else the caller's
   ``group`` (``n_runs`` with ``group="campaign"`` -> ``campaign/n_runs``), else it stays as it is.

What each stage logs (groups; curves are logged with a step, results once):

============== ========================================================================================
collect        ``campaign/`` counts; ``<controller>/<surface>/`` means of the campaign's runs
decode         ``quality/`` counts of the build (per-log counts: the ``quality/quality.json`` artefact)
train_dynamics curves ``train/<model>/`` (nll, horizon m), ``valid/<model>/rollout_error`` (and
               ``closed_loop_error`` with ``select: closed_loop``) per validation; results ``<model>/``
               (full-horizon errors), ``causal_gru/closed_loop/<surface>/``,
               ``causal_gru/closed_loop_check/<controller>/<surface>/`` and ``causal_gru/closed_loop_check/error``
train_policy   per seed (nested run), curves: ``sac/`` (losses, alpha, entropy, q) and ``episode/`` (training
               episodes in the model) every few hundred updates; ``car/`` (the check on the simulated car) and
               ``model/`` (deterministic return from fixed starts) every check window. Parent run, results:
               ``policy/car/``, ``policy/model/``, ``policy/target/``, ``abs/car/``
evaluate       ``promotion/``, ``bar/``, ``in_distribution/policy/``, ``out_of_distribution/policy/``,
               ``reality_gap/``, ``model_gap/``, ``robustness/`` (the full tables: artefacts)
============== ========================================================================================
"""

from __future__ import annotations

from collections.abc import Mapping

#: groups of keys that have none of their own: SAC's per-update statistics and the training episodes' sums
BARE: dict[str, str] = {
    "critic_loss": "sac", "actor_loss": "sac", "alpha": "sac", "entropy": "sac", "q": "sac",
    "return": "episode", "length": "episode",
}
EPISODE_PREFIX = "reward_"  #: bare keys starting so are the training episodes' reward terms: group ``episode``
SEGMENTS: dict[str, str] = {"sim": "car"}  #: segments renamed wherever they occur


def mlflow_name(key: str, group: str | None = None) -> str:
    """The MLflow name of the dotted ``key`` (module docstring); ``group`` is the section of a bare key that
    :data:`BARE` does not place."""
    parts = [SEGMENTS.get(p, p) for p in key.replace("@", "_at_").split(".")]
    if len(parts) == 1:
        first = BARE.get(key) or ("episode" if key.startswith(EPISODE_PREFIX) else group)
        if first:
            parts.insert(0, first)
    return "/".join(parts)


def mlflow_names(values: Mapping[str, float], group: str | None = None) -> dict[str, float]:
    """``values`` under their MLflow names, as floats; refuses two keys that would share a name."""
    out: dict[str, float] = {}
    for key, val in values.items():
        name = mlflow_name(key, group)
        if name in out:
            raise ValueError(f"metric keys collide in MLflow: {key!r} and another key both map to {name!r}")
        out[name] = float(val)
    return out
