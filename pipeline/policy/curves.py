"""Learning curves like the paper's policy-learning figure: mean +- standard error across seeds per window."""

from __future__ import annotations

from pathlib import Path

import numpy as np

CURVE_KEYS: tuple[str, ...] = (
    "critic_loss", "actor_loss", "alpha", "entropy", "q", "return", "reward_speed", "reward_yaw", "reward_slip",
    "length", "model.total", "sim.distance_high", "sim.distance_low", "sim.distance_split", "sim.deviation_max",
    "sim.lockup_share", "sim.score", "sim.bar",
)
PANELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("critic loss", ("critic_loss",)), ("actor loss", ("actor_loss",)), ("temperature alpha", ("alpha",)),
    ("model return per episode", ("return", "model.total")),
    ("reward terms per episode", ("reward_speed", "reward_yaw", "reward_slip")),
    ("simulator: distance (m)", ("sim.distance_high", "sim.distance_low", "sim.distance_split")),
)

#: legend names where the key alone does not say it
LABELS = {"return": "training episodes", "model.total": "fixed starts, deterministic"}


def mean_se(rows: list[dict], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Iterations, mean and standard error (0 for one seed) of ``key`` across the seeds in ``rows``."""
    by_it: dict[int, list[float]] = {}
    for r in rows:
        v = r.get(key)
        if v is not None and np.isfinite(v):
            by_it.setdefault(int(r["iteration"]), []).append(float(v))
    its = np.array(sorted(by_it))
    vals = [np.array(by_it[i]) for i in its]
    mean = np.array([v.mean() for v in vals])
    se = np.array([v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0 for v in vals])
    return its, mean, se


def plot_curves(rows: list[dict], path: str | Path, baselines: dict[str, dict[str, float]] | None = None) -> Path:
    """PNG: one panel per quantity, mean line and +-SE band across seeds; simulator distances with the
    baselines' distances as dotted lines."""
    from pipeline.plots import plt, save_figure

    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
    for ax, (title, keys) in zip(axes.flat, PANELS, strict=True):
        for key in keys:
            its, mean, se = mean_se(rows, key)
            if not len(its):
                continue
            line, = ax.plot(its, mean, lw=1.3, label=LABELS.get(key, key.removeprefix("sim.").removeprefix("reward_")))
            ax.fill_between(its, mean - se, mean + se, color=line.get_color(), alpha=0.25)
            if baselines and key.startswith("sim."):
                for style, res in zip((":", "-.", "--"), baselines.values(), strict=False):
                    if key in res:
                        ax.axhline(res[key], color=line.get_color(), ls=style, lw=0.8)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("iteration (model steps of the batch)")
        if len(keys) > 1 and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    n_seeds = len({r["seed"] for r in rows}) if rows else 0
    fig.suptitle(f"SAC in the learned model: mean +- SE over {n_seeds} seed(s)"
                 + ("; dotted/dash-dot/dashed: " + ", ".join(baselines) if baselines else ""))
    return save_figure(fig, path)
