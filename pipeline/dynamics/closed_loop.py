"""Closed-loop validation: a controller brakes inside the model from the brake-onset window, acting on the model's
own predictions, against the recording of the same controller.

:func:`model_vs_recorded` is the comparison itself (distance, stop time, speed errors, lock-up verdicts), used by
the evaluation's model gap against the simulated car and, here, against the recorded validation runs of the
campaign's deterministic controllers (:func:`by_controller`), whose error (:func:`loop_error`) can pick the
checkpoint ``train_dynamics`` keeps (``dynamics.select: closed_loop``).

The open-loop validation (``validate.py``) replays the recorded valve codes, which carry the surface (a slip rule
releases because the wheels locked). A policy trained in the model meets it closed loop, from the onset, where
nothing in the window yet tells the surface. The evaluation's ``model_gap.py`` measures that for the trained
policy against the simulated car; this check measures it at training time, on the recorded runs alone
(``bench/RESULTS.md``, "The model cannot tell the surface at brake onset").
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

import numpy as np
import pandas as pd
import torch

from pipeline.contract import DT_CONTROL, KMH_PER_MS, OBS_CHANNELS, WHEELS
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import I_V, ModelEnv, controller_act, onset_index
from pipeline.dynamics.validate import V_EPS, Rollable, steps_to_stop
from pipeline.metrics import lock_times
from pipeline.sim.controllers import Controller, RuleController, make_controller

I_AX = OBS_CHANNELS.index("ax")
I_W = [OBS_CHANNELS.index(f"w_{w}") for w in WHEELS]
Act = Callable[[torch.Tensor], torch.Tensor]  #: valve codes (B, 4) from windows (B, h, 18)
#: the campaign's controllers that act on what they measure alone: their recorded runs can be braked again in the
#: model (the random ones cannot: a closed loop of theirs is another random run)
CHECKED = ("rule", "abs")
LOCK_WEIGHT = 0.1  #: a wrong lock-up verdict costs as much as a distance 10 % off (the issue's tolerance)


@contextmanager
def surface_worlds(model: Rollable, surface: str | None) -> Iterator[None]:
    """Within the block a physics graph draws only the worlds fitted on ``surface``'s training runs (its
    ``cfg.surfaces``, the recorded surface labels: the car on that surface); every world again after it. Other
    models, no surface, or one the model has no world of: nothing changes."""
    cfg = getattr(model, "cfg", None)
    rows = [i for i, s in enumerate(getattr(cfg, "surfaces", ())) if s == surface]
    if not getattr(cfg, "physics", False) or not rows:
        yield
        return
    model.physics.use_worlds(torch.as_tensor(rows))
    try:
        yield
    finally:
        model.physics.use_worlds(None)


def recorded(eps: EpisodeSet, start: torch.Tensor) -> dict[str, np.ndarray]:
    """The recording from ``start`` to standstill: mean longitudinal acceleration ``ax`` (m/s²) and ``stop_s``."""
    ax, stop = [], []
    for e in range(len(eps)):
        n = steps_to_stop(eps.obs[e, start[e]:eps.length[e], I_V].numpy())
        ax.append(float(eps.obs[e, start[e] + 1:start[e] + 1 + n, I_AX].mean()))
        stop.append(n * DT_CONTROL)
    return {"ax": np.array(ax), "stop_s": np.array(stop)}


@torch.no_grad()
def closed_loop(model: Rollable, eps: EpisodeSet, h: int, controller: Controller, h_max: int = 500,
                device: str = "cpu", draws: int = 8) -> dict[str, np.ndarray]:
    """Every episode from its onset window, ``draws`` times (a model with a per-episode latent draws it anew
    each time; a model without one repeats itself), ``controller`` choosing the valve codes from the model's
    newest predicted observation, the driver's inputs recorded, until ``v < V_EPS`` km/h or ``h_max`` steps: mean
    predicted ``ax`` (m/s²) and ``stop_s`` (s; ``h_max`` steps when it never stops) per episode and draw
    ``(draws * E,)``, draw-major."""
    n = len(eps) * draws
    rep = EpisodeSet(eps.ids * draws, eps.obs.repeat(draws, 1, 1), eps.u.repeat(draws, 1, 1),
                     eps.length.repeat(draws))
    env = ModelEnv(model, rep, h, n, h_max, v_eps=V_EPS, device=device)
    window = env.reset_at(torch.arange(n, device=device), onset_index(rep.obs, h).to(device))
    obs, running = env.run(window, controller_act(controller), h_max)
    steps = running.sum(1)
    ax = torch.where(running, obs[..., I_AX], 0.0).sum(1) / steps
    return {"ax": ax.cpu().numpy(), "stop_s": (steps * DT_CONTROL).cpu().numpy()}


def rule_by_surface(model: Rollable, eps: EpisodeSet, manifest: pd.DataFrame, h: int, h_max: int = 500,
                    device: str = "cpu") -> dict[str, float]:
    """The check for the episodes of ``eps`` recorded with the paper's ``rule``, the rule braking in the model:
    per surface (manifest column) ``<surface>.ax_model`` / ``.ax_recorded`` (m/s²) and ``.stop_s_model`` /
    ``.stop_s_recorded`` (s), episode means, and ``.ax_model_p10`` / ``.ax_model_p90`` (m/s²), the 10th and 90th
    percentiles of the model's mean ax over every episode's draws: a latent model's spread of worlds from one
    onset (a model without a latent spreads over the episodes only). Empty when no episode was recorded with
    ``rule``."""
    meta = manifest.set_index("episode_id").loc[eps.ids]
    out: dict[str, float] = {}
    for surface in sorted(meta.loc[meta["controller"] == "rule", "surface"].unique()):
        idx = np.flatnonzero((meta["controller"] == "rule").to_numpy() & (meta["surface"] == surface).to_numpy())
        sub = EpisodeSet([eps.ids[i] for i in idx], eps.obs[idx], eps.u[idx], eps.length[idx])
        with surface_worlds(model, surface):
            model_side = closed_loop(model, sub, h, RuleController(), h_max, device)
        rec = recorded(sub, onset_index(sub.obs, h))
        for k in ("ax", "stop_s"):
            out[f"{surface}.{k}_model"] = float(model_side[k].mean())
            out[f"{surface}.{k}_recorded"] = float(rec[k].mean())
        p10, p90 = np.quantile(model_side["ax"], [0.1, 0.9])
        out[f"{surface}.ax_model_p10"], out[f"{surface}.ax_model_p90"] = float(p10), float(p90)
    return out


def distance_to_stop(v_kmh: np.ndarray, dt: float = DT_CONTROL, v_eps: float = V_EPS) -> tuple[float, float]:
    """Distance (m, trapezoid over the speed samples) and time (s) until the speed first falls below ``v_eps``."""
    below = np.flatnonzero(v_kmh < v_eps)
    n = int(below[0]) + 1 if len(below) else len(v_kmh)
    v = v_kmh[:n] / KMH_PER_MS
    return float(np.sum((v[1:] + v[:-1]) / 2) * dt) if n > 1 else 0.0, (n - 1) * dt


def compare(rec_sp: np.ndarray, model_sp: np.ndarray) -> dict[str, float]:
    """One start's comparison: speeds ``(T, 5)`` (km/h; v, then the wheels) recorded (``sim``) and in the model."""
    d_sim, t_sim = distance_to_stop(rec_sp[:, 0])
    d_model, t_model = distance_to_stop(model_sp[:, 0])
    ends = {"sim": int(round(t_sim / DT_CONTROL)) + 1, "model": int(round(t_model / DT_CONTROL)) + 1}
    n = min(len(rec_sp), *ends.values())
    err = model_sp[:n] - rec_sp[:n]
    pair = (("sim", rec_sp), ("model", model_sp))
    locked = {side: float(lock_times(x[:ends[side], 0], x[:ends[side], 1:], DT_CONTROL).sum() > 0)
              for side, x in pair}  # each side until its own standstill, on the measured 50 Hz channels
    decel = {side: float(x[0, 0] - x[n - 1, 0]) / KMH_PER_MS / max((n - 1) * DT_CONTROL, DT_CONTROL)
             for side, x in pair}
    return {"distance_sim_m": d_sim, "distance_model_m": d_model, "distance_gap_m": d_model - d_sim,
            "stop_time_sim_s": t_sim, "stop_time_model_s": t_model,
            "v_rmse_kmh": float(np.sqrt(np.mean(err[:, 0] ** 2))),
            "w_rmse_kmh": float(np.sqrt(np.mean(err[:, 1:] ** 2))),
            "decel_sim_mps2": decel["sim"], "decel_model_mps2": decel["model"],
            "lock_sim": locked["sim"], "lock_model": locked["model"]}


def model_vs_recorded(model: Rollable, data: EpisodeSet, surfaces: Sequence[str], make_act: Callable[[int], Act],
                      h: int, h_max: int = 1000, after_onset_steps: int = 0, draws: int = 1, seed: int = 0,
                      device: str = "cpu") -> list[dict[str, float]]:
    """Per recorded episode of ``data`` (one controller's runs, ``surfaces`` their labels): its closed-loop episode in
    ``model`` from the same start (the onset window, or ``after_onset_steps`` later) with the recorded driver inputs,
    the controller acting through ``make_act(n)`` (the act function for ``n`` model episodes), and
    :func:`compare`'s figures (lock-up: 1.0 when a wheel locked, the contract's thresholds on the measured 50 Hz
    channels). A physics graph draws, per surface, only the worlds fitted on that surface's recorded runs
    (:func:`surface_worlds`; a surface it has no world of draws from all); with ``draws`` > 1 every start is rolled
    out that many times and the model's figures are the means over its draws (the lock-up verdict: the share of
    draws). The draws of surface group ``g`` (in the order ``surfaces`` first shows them) come from seed
    ``seed + g``."""
    t0 = torch.minimum(onset_index(data.obs, h) + after_onset_steps, data.length - 2).clamp(min=h - 1)
    model_sp: dict[int, list[np.ndarray]] = {}
    for g, surface in enumerate(dict.fromkeys(surfaces)):
        idx = torch.tensor([i for i, s in enumerate(surfaces) if s == surface]).repeat(draws)
        sub = EpisodeSet([data.ids[i] for i in idx], data.obs[idx], data.u[idx], data.length[idx])
        with surface_worlds(model, surface):
            env = ModelEnv(model, sub, h, len(idx), h_max=h_max, v_eps=V_EPS, seed=seed + g, device=device)
            window = env.reset_at(torch.arange(len(idx), device=device), t0[idx].to(device))
            obs, _ = env.run(window, make_act(len(idx)), h_max)
        pred = torch.cat([window[:, -1:], obs], 1)[..., [I_V, *I_W]].cpu().numpy()  # (n, T, 5): v, then wheels
        for j, i in enumerate(idx.tolist()):
            model_sp.setdefault(i, []).append(pred[j])
    out = []
    for i in range(len(data)):
        start, end = int(t0[i]), int(data.length[i])
        rows = [compare(data.obs[i, start:end][:, [I_V, *I_W]].numpy(), m) for m in model_sp[i]]
        out.append({k: float(np.mean([r[k] for r in rows])) for k in rows[0]} | {"onset_step": start})
    return out


def by_controller(model: Rollable, eps: EpisodeSet, manifest: pd.DataFrame, h: int, h_max: int = 500,
                  draws: int = 1, seed: int = 0, device: str = "cpu") -> dict[str, float]:
    """The recorded runs of ``eps`` whose controller is in :data:`CHECKED` braked again in the model by the same
    controller from their onset windows (:func:`model_vs_recorded`, every cell's draws from seed ``seed``), per
    controller and surface (manifest columns; ``unlabelled`` for runs without one):
    ``<controller>.<surface>.distance_ratio`` (the model's mean distance over the recording's), ``.lock_model``
    (share of runs and draws with a lock-up), ``.lock_recorded`` (share of runs), ``.lock_disagreement`` (per run,
    the share of its draws whose verdict differs from the recording's, averaged over the runs) and
    ``.known_surface`` (1.0 when the model draws worlds fitted on that surface, or draws no worlds; 0.0 when a
    physics graph has no world of it and draws from all). Empty when no run qualifies."""
    meta = manifest.set_index("episode_id").loc[eps.ids]
    ctl = meta["controller"].astype(str).to_numpy()
    surf = meta["surface"].fillna("").astype(str).replace("", "unlabelled").to_numpy()
    cfg = getattr(model, "cfg", None)
    worlds = set(getattr(cfg, "surfaces", ())) if getattr(cfg, "physics", False) else None
    out: dict[str, float] = {}
    for name in CHECKED:
        for surface in sorted(set(surf[ctl == name])):
            idx = np.flatnonzero((ctl == name) & (surf == surface))
            sub = EpisodeSet([eps.ids[i] for i in idx], eps.obs[idx], eps.u[idx], eps.length[idx])
            rows = model_vs_recorded(model, sub, [surface] * len(idx),
                                     lambda n, name=name: controller_act(make_controller(name)), h, h_max,
                                     draws=draws, seed=seed, device=device)
            mean = {k: float(np.mean([r[k] for r in rows])) for k in ("distance_model_m", "distance_sim_m",
                                                                     "lock_model", "lock_sim")}
            key = f"{name}.{surface}"
            out[f"{key}.distance_ratio"] = mean["distance_model_m"] / max(mean["distance_sim_m"], 1e-6)
            out[f"{key}.lock_model"], out[f"{key}.lock_recorded"] = mean["lock_model"], mean["lock_sim"]
            out[f"{key}.lock_disagreement"] = float(np.mean([abs(r["lock_model"] - r["lock_sim"]) for r in rows]))
            out[f"{key}.known_surface"] = float(worlds is None or surface in worlds)
    return out


def loop_error(check: dict[str, float]) -> float:
    """One number for :func:`by_controller`'s figures, lower is better: over its cells of a known surface, the mean
    distance of the distance ratio from 1 plus :data:`LOCK_WEIGHT` times the mean lock-up disagreement; ``inf``
    when there is no such cell (nothing to select by, or a diverged model's ``nan``)."""
    cells = [k.rsplit(".", 1)[0] for k in check if k.endswith(".distance_ratio")]
    cells = [c for c in cells if check.get(f"{c}.known_surface", 1.0)]
    if not cells:
        return float("inf")
    dist = np.mean([abs(check[f"{c}.distance_ratio"] - 1.0) for c in cells])
    lock = np.mean([check[f"{c}.lock_disagreement"] for c in cells])
    out = float(dist + LOCK_WEIGHT * lock)
    return out if np.isfinite(out) else float("inf")
