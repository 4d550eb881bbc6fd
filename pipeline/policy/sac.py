"""Soft actor-critic for discrete actions (Christodoulou 2019, "SAC for discrete action settings"), exact
expectations over the policy, read top to bottom. Hyper-parameters in one place (``SACParams``).

- critic target: ``y = r + gamma (1 - terminal) sum_a' pi(a'|s') [min_j Qbar_j(s', a') - alpha log pi(a'|s')]``
  (a time-limit truncation is not terminal: its next state's value is bootstrapped; for an n-step transition
  ``r`` is the discounted sum of its k rewards and ``gamma^k`` replaces ``gamma``, see ``nstep.py``);
- critic loss: ``1/2 (Q_j(s, a) - y)^2`` for both critics;
- actor loss: ``sum_a pi(a|s) [alpha log pi(a|s) - min_j Q_j(s, a)]``;
- temperature: ``log alpha`` descends ``alpha (H(pi) - H_target)``, with ``H_target = fraction * log 256``
  (a fraction near 1 asks for a near-uniform policy and alpha runs away; 0.3 leaves room to act);
- targets: Polyak averaging with ``tau``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch

from pipeline.contract import N_JOINT_ACTIONS, N_VALVE_CODES, WHEELS
from pipeline.policy.nets import NETS, Actor, Critic, joint_log_probs
from pipeline.schema import param


@dataclass(frozen=True)
class SACParams:
    """Paper appendix values, plus the target-entropy fraction."""

    hidden: tuple[int, ...] = param((256, 256), ge=1, min_len=1)  #: widths of the FC layers
    gamma: float = param(0.99, ge=0.0, lt=1.0)  #: discount per 20 ms step
    tau: float = param(5e-3, gt=0.0, le=1.0)  #: target network update share
    lr: float = param(3e-4, gt=0.0)
    batch: int = param(256, ge=1)
    target_entropy_fraction: float = param(0.3, ge=0.0, le=1.0)  #: of the uniform policy's entropy
    init_alpha: float = param(0.1, gt=0.0)
    #: actor/critic networks, ``nets.NETS``: one MLP over the state, or one shared by the wheels
    net: str = param("joint", choices=NETS)


class SAC(torch.nn.Module):
    """Actor, two critics with target copies, and the learned temperature."""

    def __init__(self, state_dim: int, p: SACParams) -> None:
        super().__init__()
        self.p = p
        self.actor = Actor(state_dim, p.hidden, p.net)
        self.q1, self.q2 = Critic(state_dim, p.hidden, p.net), Critic(state_dim, p.hidden, p.net)
        self.q1_target, self.q2_target = copy.deepcopy(self.q1), copy.deepcopy(self.q2)
        for net in (self.q1_target, self.q2_target):
            net.requires_grad_(False)
        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(p.init_alpha)))
        self.target_entropy = p.target_entropy_fraction * math.log(N_JOINT_ACTIONS)
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr=p.lr)
        self.opt_critic = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=p.lr)
        self.opt_alpha = torch.optim.Adam([self.log_alpha], lr=p.lr)

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    def policy(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint probabilities and log-probabilities ``(B, 256)``."""
        logp = joint_log_probs(self.actor(s))
        return logp.exp(), logp

    @torch.no_grad()
    def act(self, s: torch.Tensor, deterministic: bool = False, gen: torch.Generator | None = None) -> torch.Tensor:
        """Valve codes ``(B, 4)``: per wheel the most likely code, or a sample."""
        logits = self.actor(s)
        if deterministic:
            return logits.argmax(-1)
        probs = torch.softmax(logits, -1).reshape(-1, N_VALVE_CODES)
        return torch.multinomial(probs, 1, generator=gen).view(-1, len(WHEELS))

    def soft_value(self, s: torch.Tensor, q1: Critic, q2: Critic) -> torch.Tensor:
        """``sum_a pi(a|s) [min Q(s, a) - alpha log pi(a|s)]``."""
        probs, logp = self.policy(s)
        q = torch.min(q1(s), q2(s))
        return (probs * (q - self.alpha.detach() * logp)).sum(-1)

    def update(self, s, a, r, s2, terminal, discount=None) -> dict[str, float]:
        """One gradient step on critics, actor and temperature from a batch (``discount`` per transition, default
        gamma)."""
        g = self.p.gamma if discount is None else discount
        with torch.no_grad():
            y = r + g * (1.0 - terminal) * self.soft_value(s2, self.q1_target, self.q2_target)
        q1 = self.q1(s).gather(1, a[:, None]).squeeze(1)
        q2 = self.q2(s).gather(1, a[:, None]).squeeze(1)
        critic_loss = 0.5 * ((q1 - y) ** 2).mean() + 0.5 * ((q2 - y) ** 2).mean()
        self.opt_critic.zero_grad()
        critic_loss.backward()
        self.opt_critic.step()

        probs, logp = self.policy(s)
        with torch.no_grad():
            q = torch.min(self.q1(s), self.q2(s))
        actor_loss = (probs * (self.alpha.detach() * logp - q)).sum(-1).mean()
        self.opt_actor.zero_grad()
        actor_loss.backward()
        self.opt_actor.step()

        entropy = -(probs * logp).sum(-1).detach()
        alpha_loss = (self.log_alpha.exp() * (entropy - self.target_entropy)).mean()
        self.opt_alpha.zero_grad()
        alpha_loss.backward()
        self.opt_alpha.step()

        with torch.no_grad():
            for net, tgt in ((self.q1, self.q1_target), (self.q2, self.q2_target)):
                for p, pt in zip(net.parameters(), tgt.parameters(), strict=True):
                    pt.lerp_(p, self.p.tau)
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(), "alpha": self.alpha.item(),
                "entropy": entropy.mean().item(), "q": q1.mean().item()}
