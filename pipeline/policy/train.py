"""ReinVBC's policy optimisation (paper Algorithm 1): SAC in the learned model, full-length roll-outs.

``envs`` episodes run in the model environment at once. Each starts from an h-step window of recorded data
and gets its own speed augmentation ``v_aug ~ U[l_aug, h_aug]`` (added to v and w of the states the policy sees
and stores; the model and the reward work at the recorded speeds). Each step: act, step the model, compute the
training reward on the predicted observation (the contract's terms with the profile's slip band, plus its heading
term; the contract's own reward is logged beside it as ``reward_paper``), store ``(s_aug, a, r, s'_aug,
terminal)`` (rewards summed over ``n_step`` steps), update SAC on a batch of which ``recorded_share`` comes from
the recorded braking steps (``recorded.py``) and the rest from the replay buffer; finished episodes (standstill,
or ``h_max`` steps: a truncation, bootstrapped) restart.

Two cadences report: every ``eval_every`` iterations a *check window* record (SAC statistics and finished episodes
averaged over the window, plus ``evaluate``'s checks: the rows of ``learning_curves.csv``), and every
:func:`curve_every` iterations a *curve point* (the same SAC statistics and episodes, over the last curve window
only) — the training curves, at a cadence of about :data:`CURVE_UPDATES` SAC updates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from pipeline.contract import SLIP_BAND, WHEELS
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import ModelEnv
from pipeline.policy.act import Policy
from pipeline.policy.augment import MODES, augment
from pipeline.policy.buffer import ReplayBuffer
from pipeline.policy.decisions import KINDS
from pipeline.policy.features import SCALES, input_scales, state_dim
from pipeline.policy.nstep import NStep
from pipeline.policy.recorded import RecordedTransitions
from pipeline.policy.reward import Heading, reward_terms
from pipeline.policy.sac import SAC, SACParams
from pipeline.schema import param

CURVE_UPDATES = 200  #: SAC updates per point of the training curves, at most (:func:`curve_every`)
CURVE_POINTS_PER_CHECK = 5  #: curve points per check window, at least (short runs: tests, the tiny profile)


@dataclass(frozen=True)
class PolicyTrainParams:
    """Roll-out and schedule settings (SAC's own in ``SACParams``)."""

    envs: int = param(64, ge=1)
    iterations: int = param(2000, ge=1)  #: environment steps of the whole batch
    updates_per_iteration: int = param(1, ge=1)
    warmup_iterations: int = param(50, ge=0)  #: uniform random actions first
    buffer: int = param(200_000, ge=1)  #: transitions kept
    h_max: int = param(400, ge=1)  #: steps per model episode
    aug_low_kmh: float = -10.0
    aug_high_kmh: float = 60.0
    eval_every: int = param(250, ge=1)
    n_step: int = param(1, ge=1)  #: rewards summed per critic target (``nstep.py``)
    #: share of every SAC batch drawn from the recorded braking steps (``recorded.py``)
    recorded_share: float = param(0.0, ge=0.0, lt=1.0)
    #: what a choice means: ``valve`` codes (paper) or ``slip`` targets (``decisions.py``)
    decisions: str = param("valve", choices=KINDS)
    #: speed augmentation: ``shift`` (paper) or slip-preserving ``scale`` (``augment.py``)
    aug_mode: str = param("shift", choices=MODES)
    #: policy input normalisation: ``data`` (paper) or ``floored`` (``features.py``)
    input_scales: str = param("data", choices=SCALES)
    #: per rad of heading error beyond the tolerance, added to the contract's reward
    heading_weight: float = param(0.0, ge=0.0)
    heading_tolerance_deg: float = param(0.0, ge=0.0)  #: heading error the term leaves free (``reward.Heading``)
    heading_input: bool = False  #: the policy also sees that heading error (``features.state_features``)
    #: the slip band of the training reward (contract: 0.1-0.2)
    slip_band: tuple[float, float] = param(SLIP_BAND, ge=0.0, le=1.0, ordered="<")
    #: control steps a sampled choice is held in the roll-outs (1: a new one every step)
    decision_steps: int = param(1, ge=1)
    seed: int = param(0, ge=0)

    def check_recorded(self) -> None:
        """Raise unless recorded transitions (``recorded_share > 0``) can mix with these roll-outs."""
        if self.decisions != "valve" or self.heading_weight or tuple(self.slip_band) != SLIP_BAND \
                or self.decision_steps != 1:
            raise ValueError("recorded_share > 0 needs decisions: valve, heading_weight: 0, the contract's "
                             "slip_band and decision_steps: 1 (recorded valve codes are not slip choices, recorded "
                             "steps last one cycle, recorded returns hold the contract's reward only)")


def curve_every(p: PolicyTrainParams) -> int:
    """Iterations per training-curve point: :data:`CURVE_UPDATES` SAC updates, or fewer so that every check window
    (``eval_every``) holds at least :data:`CURVE_POINTS_PER_CHECK` points (paper profile: every 200 iterations,
    500 points per seed; tiny: every 6)."""
    return max(1, min(math.ceil(CURVE_UPDATES / p.updates_per_iteration), p.eval_every // CURVE_POINTS_PER_CHECK))


def _means(rows: list[dict[str, float]]) -> dict[str, float]:
    """Per key, the mean over ``rows`` (all with the same keys); {} for none."""
    return {k: sum(d[k] for d in rows) / len(rows) for k in rows[0]} if rows else {}


def train_policy(env: ModelEnv, norm: dict[str, torch.Tensor], steering_ratio: float, wheelbase_m: float,
                 p: PolicyTrainParams, sp: SACParams, evaluate: Callable[[Policy], dict[str, float]] | None = None,
                 log: Callable[[int, dict[str, float], Policy], None] | None = None, progress: bool = True,
                 recorded: EpisodeSet | None = None, curve: Callable[[int, dict[str, float]], None] | None = None
                 ) -> tuple[SAC, list[dict[str, float]]]:
    """Train SAC in ``env``; returns the agent and the log records (per ``eval_every`` window).

    ``recorded`` (the training episodes) is needed when ``p.recorded_share > 0``: its braking steps fill that
    share of every batch.

    ``evaluate(policy)`` (e.g. the simulator check) adds its metrics to each window's record; ``log(iteration,
    record, policy)`` sees every record with the policy as it is at that moment. ``curve(iteration, point)`` sees
    every :func:`curve_every` iterations (and at the end of every check window) the SAC statistics and finished
    episodes of the iterations since its last call; none before the first update or episode.
    """
    from tqdm import tqdm

    torch.manual_seed(p.seed)
    gen = torch.Generator(device=env.device).manual_seed(p.seed)
    h = env.h
    agent = SAC(state_dim(h, p.heading_input), sp).to(env.device)
    policy = Policy(agent.actor, *input_scales(norm["obs_mean"], norm["obs_std"], p.input_scales), h, p.decisions,
                    p.heading_input, steering_ratio, wheelbase_m)
    buf = ReplayBuffer(p.buffer, state_dim(h, p.heading_input), env.device)
    # a held choice is one transition over its steps: the critic values holding it, not one 20 ms step of it
    nstep = NStep(p.n_step * p.decision_steps, sp.gamma)
    u = torch.zeros(env.b, len(WHEELS), dtype=torch.long, device=env.device)  # the choices being held

    def v_aug(n: int) -> torch.Tensor:
        return p.aug_low_kmh + (p.aug_high_kmh - p.aug_low_kmh) * torch.rand(n, generator=gen, device=env.device)

    n_rec = round(p.recorded_share * sp.batch)
    if n_rec and recorded is None:
        raise ValueError("recorded_share > 0 needs the recorded episodes (train_policy(..., recorded=...))")
    if n_rec:
        p.check_recorded()
    steps = RecordedTransitions(recorded, h, steering_ratio, wheelbase_m, p.n_step, sp.gamma,
                                device=env.device) if n_rec else None

    def batch() -> tuple[torch.Tensor, ...]:
        if steps is None:
            return buf.sample(sp.batch, gen)
        rec = steps.sample(n_rec, v_aug(n_rec), policy.state, gen, p.aug_mode)
        return tuple(torch.cat(parts) for parts in zip(buf.sample(sp.batch - n_rec, gen), rec, strict=True))

    window = env.reset()
    aug = v_aug(env.b)
    heading = Heading(env.b, p.heading_weight, steering_ratio, wheelbase_m, env.device,
                      tolerance_rad=math.radians(p.heading_tolerance_deg))
    ep_ret = torch.zeros(env.b, device=env.device)
    ep_terms = {k: torch.zeros(env.b, device=env.device) for k in ("speed", "yaw", "slip", "heading", "paper")}
    finished: list[dict[str, float]] = []
    records, window_stats = [], []
    every, since = curve_every(p), (0, 0)  # the curve window starts at these indices of window_stats, finished
    for it in tqdm(range(p.iterations), desc="sac", unit="it", disable=not progress):
        s = policy.state(augment(window, aug, p.aug_mode), heading.psi)
        if it < p.warmup_iterations:
            new = torch.randint(0, 4, (env.b, len(WHEELS)), generator=gen, device=env.device)
        else:
            new = agent.act(s, gen=gen)
        decide = env.steps % p.decision_steps == 0  # a new choice every decision_steps of each episode
        u = torch.where(decide[:, None], new, u)
        window2, term, trunc = env.step(policy.codes(window, u, heading.psi))
        paper = reward_terms(window2[:, -1], steering_ratio, wheelbase_m)  # the contract's
        terms = paper if tuple(p.slip_band) == SLIP_BAND else reward_terms(window2[:, -1], steering_ratio,
                                                                          wheelbase_m, band=p.slip_band)
        terms["paper"] = paper["total"]
        terms["heading"] = heading.step(window2[:, -1])
        terms["total"] = terms["total"] + terms["heading"]
        s2 = policy.state(augment(window2, aug, p.aug_mode), heading.psi)
        a = torch.where(decide, u[:, 0] + 4 * u[:, 1] + 16 * u[:, 2] + 64 * u[:, 3], -1)  # -1: inside a hold
        if (done_steps := nstep.push(s, a, terms["total"], s2, term, trunc)) is not None:
            keep = done_steps[1] >= 0
            buf.add(*(x[keep] for x in done_steps))
        ep_ret += terms["total"]
        for k in ep_terms:
            ep_terms[k] += terms[k]
        done = (term | trunc).nonzero().flatten()
        if len(done):
            for i in done.tolist():
                terms_i = {f"reward_{k}": float(v[i]) for k, v in ep_terms.items()}
                finished.append({"return": float(ep_ret[i]), **terms_i, "length": float(env.steps[i])})
            ep_ret[done] = 0.0
            for v in ep_terms.values():
                v[done] = 0.0
            heading.reset(done)
            window2 = env.reset(done)
            aug[done] = v_aug(len(done))
        window = window2
        if it >= p.warmup_iterations:
            for _ in range(p.updates_per_iteration):
                window_stats.append(agent.update(*batch()))
        check = (it + 1) % p.eval_every == 0 or it + 1 == p.iterations
        if curve and (check or (it + 1) % every == 0):
            if point := _means(window_stats[since[0]:]) | _means(finished[since[1]:]):
                curve(it + 1, point)
            since = (len(window_stats), len(finished))
        if check:
            rec = {"iteration": it + 1} | _means(window_stats) | _means(finished)
            if evaluate is not None:
                rec |= evaluate(policy)
            records.append(rec)
            if log:
                log(it + 1, rec, policy)
            window_stats, finished, since = [], [], (0, 0)
    return agent, records
