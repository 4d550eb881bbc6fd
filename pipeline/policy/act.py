"""The trained policy as the car's controller: ``act(window) -> valve codes``, and the simulator adapter."""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import torch

from pipeline.contract import N_VALVE_CODES
from pipeline.policy.decisions import check_kind, uses_heading, valve_codes
from pipeline.policy.features import state_features
from pipeline.policy.nets import Actor
from pipeline.policy.reward import Heading
from pipeline.sim.controllers.base import Controller


class Policy:
    """A deterministic braking policy over the h-step window of observations (contract units).

    ``decisions`` says what the actor's four choices per wheel mean (``decisions.py``): the valve codes
    themselves (``valve``, the paper's) or slip targets that the window's inner loop turns into codes (``slip``).
    ``heading``: the actor also takes the heading error integrated since the brake onset (rad; ``psi`` below),
    which the car's controller keeps (:class:`HeadingIntegrator`) with the car's ``steering_ratio`` and
    ``wheelbase_m``; the yaw guard of ``slip_yaw`` decisions takes it too, with or without ``heading``
    (``takes_heading``).
    """

    def __init__(self, actor: Actor, obs_mean: torch.Tensor, obs_std: torch.Tensor, h: int,
                 decisions: str = "valve", heading: bool = False, steering_ratio: float = 15.5,
                 wheelbase_m: float = 2.68) -> None:
        self.actor, self.obs_mean, self.obs_std, self.h = actor.eval(), obs_mean, obs_std, h
        self.decisions = check_kind(decisions)
        self.heading, self.steering_ratio, self.wheelbase_m = heading, steering_ratio, wheelbase_m

    @property
    def takes_heading(self) -> bool:
        """Whether the codes depend on the heading error since onset: the actor's input or the yaw guard."""
        return self.heading or uses_heading(self.decisions)

    def state(self, window: torch.Tensor, psi: torch.Tensor | None = None) -> torch.Tensor:
        """The network input (``features.py``): the normalised window, the slip per step and wheel, and for a
        heading policy the heading error ``psi (B,)`` (rad; 0 when not given)."""
        if not self.heading:
            return state_features(window, self.obs_mean, self.obs_std)
        psi = torch.zeros(window.shape[0], device=window.device) if psi is None else psi
        return state_features(window, self.obs_mean, self.obs_std, psi)

    def frozen(self) -> Policy:
        """A snapshot on the CPU with an actor of its own (training goes on with this one)."""
        return Policy(copy.deepcopy(self.actor).cpu(), self.obs_mean.detach().cpu().clone(),
                      self.obs_std.detach().cpu().clone(), self.h, self.decisions, self.heading, self.steering_ratio,
                      self.wheelbase_m)

    def codes(self, window: torch.Tensor, choice: torch.Tensor, psi: torch.Tensor | None = None) -> torch.Tensor:
        """Valve codes ``(B, 4)`` that the choices ``(B, 4)`` mean for windows ``(B, h, 18)`` (and the heading
        errors since onset ``psi (B,)``, rad, which the yaw guard firms up with)."""
        return valve_codes(self.decisions, window, choice, self.steering_ratio, self.wheelbase_m, psi)

    def code_scores(self, window: torch.Tensor, psi: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, 4, 4)`` per wheel and valve code, whose argmax is the command: the actor's logits for ``valve``
        decisions, the one-hot of the inner loop's code for ``slip`` (what the deployment exports compute)."""
        logits = self.actor(self.state(window, psi))
        if self.decisions == "valve":
            return logits
        return torch.nn.functional.one_hot(self.codes(window, logits.argmax(-1), psi), N_VALVE_CODES).to(logits.dtype)

    @torch.no_grad()
    def act(self, window: np.ndarray | torch.Tensor, psi: np.ndarray | torch.Tensor | None = None) -> np.ndarray:
        """Valve codes ``(B, 4)`` for windows ``(B, h, 18)`` (and heading errors ``psi (B,)`` rad)."""
        w = torch.as_tensor(np.asarray(window, dtype=np.float32))
        p = None if psi is None else torch.as_tensor(np.asarray(psi, dtype=np.float32))
        return self.code_scores(w, p).argmax(-1).numpy().astype(np.int64)


class FixedChoices:
    """Stands in for a :class:`Policy` with one fixed choice per wheel and no actor: what each meaning of a
    decision does on its own (``bench/slip_decisions.py``, tests)."""

    heading = False

    def __init__(self, choice: tuple[int, int, int, int], decisions: str = "slip", h: int = 20,
                 steering_ratio: float = 15.5, wheelbase_m: float = 2.68) -> None:
        self.choice, self.decisions, self.h = torch.tensor(choice), check_kind(decisions), h
        self.steering_ratio, self.wheelbase_m = steering_ratio, wheelbase_m
        self.takes_heading = uses_heading(self.decisions)

    def act(self, window: np.ndarray | torch.Tensor, psi: np.ndarray | None = None) -> np.ndarray:
        w = torch.as_tensor(np.asarray(window, dtype=np.float32))
        p = None if psi is None else torch.as_tensor(np.asarray(psi, dtype=np.float32))
        codes = valve_codes(self.decisions, w, self.choice.expand(len(w), -1), self.steering_ratio, self.wheelbase_m,
                            p)
        return codes.numpy().astype(np.int64)


class HeadingIntegrator:
    """The heading error since the brake onset ``psi`` (rad, + = turned left) that a policy takes when its codes
    depend on it (``Policy.takes_heading``: a heading actor, or the yaw guard of ``slip_yaw`` decisions), from
    successive observations: ``reward.Heading``'s sum (the same as in training), 0 at the first observation and
    whenever the pedal force is below ``reward.ONSET_N``, so it starts again at every brake application."""

    def __init__(self, steering_ratio: float, wheelbase_m: float) -> None:
        self.steering_ratio, self.wheelbase_m = steering_ratio, wheelbase_m
        self.sum: Heading | None = None

    def reset(self) -> None:
        self.sum = None

    def update(self, obs: np.ndarray) -> np.ndarray:
        """Take the newest observations ``(B, 18)``; the heading errors ``(B,)`` including them."""
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if self.sum is None:
            self.sum = Heading(len(o), 0.0, self.steering_ratio, self.wheelbase_m)
        else:
            self.sum.step(o)
        return self.sum.psi.numpy().astype(np.float64)


def rollout_act(policy: Policy) -> Callable[[torch.Tensor], torch.Tensor]:
    """``policy`` as a function of the successive windows of one closed-loop roll-out (``ModelEnv.run``): codes on
    the windows' device; a policy that takes the heading error (``Policy.takes_heading``) gets it integrated over
    the roll-out's newest samples (from 0 at its first window). Make a new one per roll-out."""
    heading = HeadingIntegrator(policy.steering_ratio, policy.wheelbase_m)

    def act(window: torch.Tensor) -> torch.Tensor:
        w = window.cpu()
        psi = heading.update(w[:, -1].numpy()) if policy.takes_heading else None
        return torch.as_tensor(policy.act(w, psi), device=window.device)

    return act


class PolicyController(Controller):
    """Runs a :class:`Policy` on the simulator's measured 50 Hz observations (keeps the h-step window and the
    heading error since onset, for the actor's input and the yaw guard)."""

    name = "policy"

    def __init__(self, policy: Policy | FixedChoices) -> None:
        self.policy = policy
        self.heading = HeadingIntegrator(policy.steering_ratio, policy.wheelbase_m)

    def reset(self, seeds: np.ndarray) -> None:
        super().reset(seeds)
        self.window: np.ndarray | None = None
        self.heading.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.window is None:
            self.window = np.repeat(obs[:, None].astype(np.float32), self.policy.h, axis=1)
        else:
            self.window = np.concatenate([self.window[:, 1:], obs[:, None].astype(np.float32)], axis=1)
        psi = self.heading.update(obs)
        return self.policy.act(self.window, psi if self.policy.takes_heading else None)
