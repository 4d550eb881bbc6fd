"""Training the dynamics model (paper eq. model_obj): one-step plus multi-step roll-out likelihood.

For each batch of windows the model reads ``h`` real observations, then rolls ``m`` steps feeding itself its own
mean predictions (recorded valve codes and driver inputs from the data), and the loss is the Gaussian negative
log-likelihood of the recorded dynamic variables at every step (averaged; steps past an episode's end are
masked). A model with a per-episode latent (``ModelConfig.latent``) draws ``z`` from its posterior over the
whole segment and adds ``kl_weight`` times the KL divergence to its prior given the window, per predicted
number (the ELBO's scale at ``kl_weight = 1``; larger values let ``z`` carry only what pays most, the surface).
The horizon grows linearly from 1 to ``m`` over the first ``curriculum`` share of the epochs. Adam,
gradient-norm clipping, and the best model by validation roll-out error is kept (early stopping). With
``select: closed_loop`` each validation also runs a closed-loop check (lower is better; ``closed_loop.py``) and the
kept model is the one with the best check among the validations whose roll-out error is within
``select_tolerance`` of the best (:func:`pick`): the open loop may not get worse by more than that.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from pipeline.contract import DYNAMIC_CHANNELS
from pipeline.dynamics.data import EpisodeSet, sample_windows
from pipeline.dynamics.model import DynamicsModel, gaussian_nll, kl_normal
from pipeline.schema import param


@dataclass(frozen=True)
class TrainParams:
    """Hyper-parameters of one training run (paper appendix values in the ``paper`` profile)."""

    epochs: int = param(30, ge=1)
    batch: int = param(128, ge=1)
    lr: float = param(1e-3, gt=0.0)
    m: int = param(20, ge=1)  #: longest roll-out horizon (steps)
    curriculum: float = param(0.5, ge=0.0, le=1.0)  #: share of epochs over which the horizon grows from 1 to m
    grad_clip: float = param(1.0, gt=0.0)  #: gradient norm clipped to
    eval_every: int = param(2, ge=1)  #: epochs between validation roll-outs
    patience: int = param(6, ge=1)  #: evaluations without improvement before stopping
    seed: int = param(0, ge=0)
    kl_weight: float = param(1.0, ge=0.0)  #: weight of the latent's KL term (models with ``latent > 0`` only)
    physics_lr: float = param(1e-2, gt=0.0)  #: Adam step of a physics graph's gains and worlds (log-scale parameters)
    #: the model kept: best open-loop roll-out error, or best closed-loop check within ``select_tolerance`` of it
    select: str = param("open_loop", choices=("open_loop", "closed_loop"))
    select_tolerance: float = param(0.1, ge=0.0)  #: share the kept model's roll-out error may exceed the best's


def horizon(epoch: int, p: TrainParams) -> int:
    """The roll-out horizon of an epoch under the curriculum."""
    ramp = max(1, math.ceil(p.curriculum * p.epochs))
    return min(p.m, 1 + (p.m - 1) * epoch // ramp) if p.m > 1 else 1


def rollout_loss(model: DynamicsModel, obs: torch.Tensor, u: torch.Tensor, valid: torch.Tensor,
                 kl_weight: float = 1.0, world: torch.Tensor | None = None, lateral: torch.Tensor | None = None
                 ) -> torch.Tensor:
    """Mean NLL over the ``m`` roll-out steps of windows from :func:`sample_windows` (plus the latent's KL); a
    physics graph rolls each window out in its own episode's world (``world (B, 6)``, ``worlds.py``), in the
    plane from the car's lateral speed at the window's start (``lateral (B,)``, m/s)."""
    h = model.cfg.h
    m = valid.shape[1]
    state = model.warm_up(obs[:, :h], lateral=lateral)
    if isinstance(state, dict) and "u_prev" in state:  # the recorded code before the first predicted step
        state["u_prev"] = u[:, h - 2]
    if model.cfg.physics:
        if world is None:
            raise ValueError("a physics graph's roll-out loss needs each window's world")
        state["world"] = world
    kl = obs.new_zeros(())
    if model.cfg.latent:
        seen = torch.cat([valid.new_ones(valid.shape[0], h), valid], dim=1)
        mu, log_std = model.encode(obs, u, seen)
        state["z"] = mu + torch.randn_like(mu) * log_std.exp()
        kl = kl_normal(mu, log_std, *model.prior_of(obs[:, :h])).sum()
    cur = obs[:, h - 1]
    total, count = obs.new_zeros(()), obs.new_zeros(())
    for k in range(m):
        real_next = obs[:, h + k]
        nxt, mean, log_std = model.predict(state, cur, u[:, h - 1 + k], real_next)
        nll = gaussian_nll(mean, log_std, model.target(cur, real_next)).mean(-1)
        w = valid[:, k].float()
        total = total + (nll * w).sum()
        count = count + w.sum()
        if k + 1 < m:
            state = model.advance(state, nxt)
            cur = nxt
    return (total + kl_weight * kl / len(DYNAMIC_CHANNELS)) / count.clamp_min(1.0)


def pick(scores: list[float], checks: list[float], tolerance: float) -> int | None:
    """The validation kept: the best (lowest) ``checks`` entry among those whose ``scores`` entry is within
    ``tolerance`` (a share) of the best score, the better score then the earlier on a tie; with no finite check,
    the best score. Non-finite figures (a diverged model) count as the worst; ``None`` when no score is finite."""
    def finite(x: float) -> float:
        return x if math.isfinite(x) else math.inf

    scores, checks = [finite(x) for x in scores], [finite(x) for x in checks]
    if not scores or math.isinf(min(scores)):
        return None
    if all(math.isinf(c) for c in checks):
        return min(range(len(scores)), key=lambda i: (scores[i], i))
    bound = min(scores) * (1.0 + tolerance)
    ok = [i for i, x in enumerate(scores) if x <= bound]
    return min(ok, key=lambda i: (checks[i], scores[i], i))


def train(model: DynamicsModel, train_eps: EpisodeSet, p: TrainParams,
          validate: Callable[[DynamicsModel], float] | None = None,
          log: Callable[[int, dict[str, float]], None] | None = None, device: str = "cpu",
          progress: bool = True, check: Callable[[DynamicsModel], float] | None = None
          ) -> tuple[DynamicsModel, list[dict[str, float]]]:
    """Train ``model``; returns the kept model (by ``validate``, lower is better; with ``p.select ==
    "closed_loop"`` and a ``check``, by :func:`pick` over both) and the per-epoch history (``val_rollout_error``
    and, where finite, ``val_closed_loop_error`` at the validations, ``kept`` 1.0 on the kept one's epoch)."""
    from tqdm import tqdm

    gen = torch.Generator().manual_seed(p.seed)
    torch.manual_seed(p.seed)
    model.to(device)
    physics = list(model.physics.parameters()) if model.cfg.physics else []
    ids = {id(q) for q in physics}
    opt = torch.optim.Adam([{"params": [q for q in model.parameters() if id(q) not in ids]},
                            {"params": physics, "lr": p.physics_lr}], lr=p.lr)
    n_trans = int((train_eps.length - model.cfg.h).clamp_min(1).sum())
    per_epoch = max(1, math.ceil(n_trans / p.batch))
    best, best_score, best_at, waited, history = copy.deepcopy(model.state_dict()), math.inf, None, 0, []
    closed = p.select == "closed_loop" and check is not None and validate is not None
    kept: list[tuple[int, float, float, dict]] = []  # (history index, score, check, state) per validation
    bar = tqdm(range(p.epochs), desc="dynamics", unit="epoch", disable=not progress)
    for epoch in bar:
        m = horizon(epoch, p)
        model.train()
        losses = []
        for _ in range(per_epoch):
            obs, u, valid, e, vy0 = (t.to(device) for t in sample_windows(train_eps, p.batch, model.cfg.h, m, gen,
                                                                               True))
            world = model.physics.worlds(e) if model.cfg.physics else None
            loss = rollout_loss(model, obs, u, valid, p.kl_weight, world, vy0)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), p.grad_clip)
            opt.step()
            losses.append(loss.item())
        rec = {"epoch": epoch, "horizon": m, "train_nll": sum(losses) / len(losses)}
        if validate is not None and (epoch % p.eval_every == p.eval_every - 1 or epoch == p.epochs - 1):
            model.eval()
            with torch.no_grad():
                score = validate(model)
            rec["val_rollout_error"] = score
            if closed:
                with torch.no_grad():
                    error = check(model)
                if math.isfinite(error):  # inf: nothing to check on (no run of a checked controller)
                    rec["val_closed_loop_error"] = error
                kept.append((len(history), score, error, copy.deepcopy(model.state_dict())))
            if score < best_score:
                best, best_score, best_at, waited = copy.deepcopy(model.state_dict()), score, len(history), 0
            else:
                waited += 1
        history.append(rec)
        if log:
            log(epoch, rec)
        bar.set_postfix(nll=f"{rec['train_nll']:.3f}", m=m, val=f"{best_score:.3f}")
        if validate is not None and waited >= p.patience:
            break
    i = pick([k[1] for k in kept], [k[2] for k in kept], p.select_tolerance) if kept else None
    if i is not None:
        best, best_at = kept[i][3], kept[i][0]
    if best_at is not None:
        history[best_at]["kept"] = 1.0
    if validate is not None:
        model.load_state_dict(best)
    model.eval()
    return model, history


def fit_worlds(model: DynamicsModel, eps: EpisodeSet, steps: int = 60, m: int = 4, batch: int = 64,
               lr: float = 0.1, seed: int = 0, surfaces: list[str] | None = None) -> torch.Tensor:
    """World rows ``(E, 6)`` (``worlds.py``) for episodes the physics graph was not trained on, their levels fitted
    by its roll-out likelihood over each episode's own windows with everything else frozen: the friction a new
    recording shows (the open-loop validation replays each validation run in its own world). With ``surface``
    worlds a run of a recorded surface (``surfaces``, one label per episode) starts from that surface's world and
    keeps its shape, its level within the spread; any other run starts from the mean world."""
    ph = model.physics
    labels = list(surfaces) if surfaces is not None else [""] * len(eps)
    if len(labels) != len(eps):
        raise ValueError(f"fit_worlds: {len(labels)} surface labels for {len(eps)} episodes")
    start, known = ph.start_for(labels), ph.known(labels)
    raw = start.new_zeros(len(eps), 2).requires_grad_(True)
    opt = torch.optim.Adam([raw], lr=lr)
    gen = torch.Generator().manual_seed(seed)
    was, flags = model.training, [q.requires_grad for q in model.parameters()]
    model.eval()
    for q in model.parameters():
        q.requires_grad_(False)
    try:
        with torch.enable_grad():  # also inside a validation under no_grad
            for _ in range(steps):
                obs, u, valid, e, vy0 = (t.to(raw.device) for t in sample_windows(eps, batch, model.cfg.h, m, gen,
                                                                                   True))
                loss = rollout_loss(model, obs, u, valid, world=ph.relevel(start[e], raw[e], known[e]), lateral=vy0)
                opt.zero_grad()
                loss.backward()
                opt.step()
    finally:
        for q, flag in zip(model.parameters(), flags, strict=True):
            q.requires_grad_(flag)
        model.train(was)
    return ph.relevel(start, raw.detach(), known)
