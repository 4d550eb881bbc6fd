"""Figures people read instead of numbers: a braking run like the paper's speed-curve figures."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.contract import WHEELS, slip_ratio  # noqa: E402
from pipeline.fileio import atomic_path  # noqa: E402

WHEEL_COLOURS = {"fl": "tab:blue", "fr": "tab:orange", "rl": "tab:green", "rr": "tab:red"}


def braking_figure(t: np.ndarray, ch: dict[str, np.ndarray], title: str, path: str | Path,
                   u: np.ndarray | None = None, t_u: np.ndarray | None = None) -> Path:
    """PNG: vehicle speed (dashed) and wheel speeds (solid), slips, wheel pressures, valve codes.

    ``ch`` maps contract channel names to arrays over ``t`` (s): ``v`` (km/h), any of ``w_*`` (km/h) and ``p_*``
    (MPa); a trace the log lacks is left out and its panel says so. ``u (T50, 4)`` valve codes at times ``t_u``
    (a column of NaN: that wheel's code is not logged).
    """
    rows = 4 if u is not None else 3
    fig, ax = plt.subplots(rows, 1, figsize=(9, 2.3 * rows), sharex=True)
    wheels = [w for w in WHEELS if f"w_{w}" in ch]
    ax[0].plot(t, ch["v"], "k--", lw=1.5, label="v")
    for w in wheels:
        ax[0].plot(t, ch[f"w_{w}"], color=WHEEL_COLOURS[w], lw=1, label=f"w_{w}")
    ax[0].set_ylabel("speed (km/h)")
    ax[0].legend(ncol=5, fontsize=8)
    _absent(ax[0], [f"w_{w}" for w in WHEELS if w not in wheels])
    if wheels:
        eta = np.clip(slip_ratio(ch["v"], np.stack([ch[f"w_{w}"] for w in wheels], axis=1)), 0, 1)
        for j, w in enumerate(wheels):
            ax[1].plot(t, eta[:, j], color=WHEEL_COLOURS[w], lw=1)
    _absent(ax[1], [] if wheels else ["wheel speeds"])
    ax[1].axhspan(0.1, 0.2, color="0.9", zorder=0)
    ax[1].set_ylabel("slip")
    for w in WHEELS:
        if f"p_{w}" in ch:
            ax[2].plot(t, ch[f"p_{w}"], color=WHEEL_COLOURS[w], lw=1)
    _absent(ax[2], [f"p_{w}" for w in WHEELS if f"p_{w}" not in ch])
    ax[2].set_ylabel("pressure (MPa)")
    if u is not None:
        for j, w in enumerate(WHEELS):
            ax[3].step(t_u, u[:, j] + 0.08 * (j - 1.5), where="post", color=WHEEL_COLOURS[w], lw=1)
        _absent(ax[3], [f"u_{w}" for j, w in enumerate(WHEELS) if np.isnan(u[:, j]).all()])
        ax[3].set_yticks([0, 1, 2, 3], ["hold", "incr", "decr", "none"])
        ax[3].set_ylabel("valve")
    ax[-1].set_xlabel("t (s)")
    fig.suptitle(title)
    return save_figure(fig, path)


def _absent(ax, names: list[str]) -> None:
    """Say on the panel which traces the log lacks."""
    if names:
        ax.text(0.5, 0.5, f"not in this log: {', '.join(names)}", transform=ax.transAxes, ha="center",
                va="center", fontsize=9, color="0.4")


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Lay out, write atomically as PNG, and close a figure."""
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path


def suite_bars(cells: dict[str, dict], controllers: list[str], title: str, path: str | Path) -> Path:
    """PNG like the paper's in-distribution bar chart: per scenario, each controller's braking distance (m) and
    deviation (deg, log scale), mean with std error bars. ``cells[scenario][controller]`` has ``distance_m``,
    ``distance_std``, ``deviation_deg``, ``deviation_std`` attributes (:class:`pipeline.evaluate.tables.Cell`)."""
    scen = list(cells)
    width = 0.8 / max(len(controllers), 1)
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    x = np.arange(len(scen))
    for k, c in enumerate(controllers):
        get = lambda f, c=c: np.array([getattr(cells[s][c], f) if c in cells[s] else np.nan for s in scen])  # noqa: E731
        off = x + (k - (len(controllers) - 1) / 2) * width
        ax[0].bar(off, get("distance_m"), width, yerr=get("distance_std"), label=c, capsize=2)
        dev = np.maximum(get("deviation_deg"), 1e-2)
        ax[1].bar(off, dev, width, yerr=np.minimum(get("deviation_std"), dev * 0.99), capsize=2)
    ax[1].set_yscale("log")
    ax[0].set_ylabel("braking distance (m)")
    ax[1].set_ylabel("braking deviation (°, log)")
    for a in ax:
        a.set_xticks(x, [s.replace("_", " ") for s in scen], fontsize=8)
    ax[0].legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)
