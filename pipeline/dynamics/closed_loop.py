"""Closed-loop validation: a controller brakes inside the model from the brake-onset window, acting on the model's
own predictions, against the recording of the same controller.

The open-loop validation (``validate.py``) replays the recorded valve codes, which carry the surface (a slip rule
releases because the wheels locked). A policy trained in the model meets it closed loop, from the onset, where
nothing in the window yet tells the surface. The evaluation's ``model_gap.py`` measures that for the trained
policy against the simulated car; this check measures it at training time, on the recorded runs alone
(``bench/RESULTS.md``, "The model cannot tell the surface at brake onset").
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pandas as pd
import torch

from pipeline.contract import DT_CONTROL, OBS_CHANNELS
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import I_V, ModelEnv, controller_act, onset_index
from pipeline.dynamics.validate import V_EPS, Rollable, steps_to_stop
from pipeline.sim.controllers import Controller, RuleController

I_AX = OBS_CHANNELS.index("ax")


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
