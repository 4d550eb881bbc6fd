"""The learned model as an environment: B braking episodes at once, entirely on the tensor device.

``reset`` starts every episode from an h-step window of real observations sampled from the dataset (the
episode and its start ``t0``); ``step(u)`` predicts the next observation for all of them, takes the driver's
inputs at t+1 from the same recorded episode (held at its last value past its end), and reports termination
when the speed falls below ``v_eps`` or after ``h_max`` steps. The h-step window of each episode is kept for the
policy (``window``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.dynamics.data import EpisodeSet, lateral_speed
from pipeline.dynamics.validate import Rollable
from pipeline.sim.controllers import Controller

I_V = OBS_CHANNELS.index("v")
I_FB = OBS_CHANNELS.index("f_brake")
BRAKING_N = 30.0


def onset_index(obs: torch.Tensor, h: int) -> torch.Tensor:
    """Per episode of ``obs (E, T, 18)`` the first 50 Hz step with braking (pedal force above ``BRAKING_N`` N), at
    least ``h - 1`` (a full window behind it)."""
    braking = obs[..., I_FB] > BRAKING_N
    first = torch.where(braking.any(1), braking.float().argmax(1), torch.zeros(len(obs), dtype=torch.long))
    return first.clamp(min=h - 1)


class ModelEnv:
    """Batched roll-outs in a learned dynamics model."""

    def __init__(self, model: Rollable, data: EpisodeSet, h: int, batch: int, h_max: int = 500, v_eps: float = 1.0,
                 sample: bool = False, seed: int = 0, device: str = "cpu", min_start_speed: float = 5.0,
                 braking_starts: bool = False) -> None:
        self.model, self.h, self.b, self.h_max, self.v_eps, self.sample = model, h, batch, h_max, v_eps, sample
        self.device = device
        self.obs_data = data.obs.to(device)
        self.u_data = data.u.to(device)  # the recorded codes: the one before a start acts into its first step
        self.length = data.length.to(device)
        self.gen = torch.Generator(device=device).manual_seed(seed)
        # valid starts: a full window behind, a next sample ahead, still moving
        t = torch.arange(self.obs_data.shape[1], device=device)
        ok = (t[None] >= h - 1) & (t[None] < self.length[:, None] - 1) & (self.obs_data[..., I_V] > min_start_speed)
        if braking_starts:  # only windows that end while the driver brakes (the part the policy controls)
            ok &= self.obs_data[..., I_FB] > BRAKING_N
        self.starts = ok.nonzero()
        # a model in the plane starts from the car's lateral speed at the window's start (0 before the onset)
        planar = getattr(getattr(model, "cfg", None), "planar", False)
        self.lateral = lateral_speed(self.obs_data) if planar else None
        if not len(self.starts):
            raise ValueError("no episode offers an h-step window while moving; is the dataset empty?")

    def reset(self, idx: torch.Tensor | None = None) -> torch.Tensor:
        """Start (or restart the rows ``idx`` of) the batch; returns the windows ``(B, h, 18)``."""
        full = idx is None
        idx = torch.arange(self.b, device=self.device) if full else idx
        pick = self.starts[torch.randint(len(self.starts), (len(idx),), generator=self.gen, device=self.device)]
        return self.reset_at(pick[:, 0], pick[:, 1], None if full else idx)

    @torch.no_grad()
    def reset_at(self, ep: torch.Tensor, t0: torch.Tensor, idx: torch.Tensor | None = None) -> torch.Tensor:
        """Start rows ``idx`` (all when None) from recorded episode ``ep`` at step ``t0`` (its window's end)."""
        full = idx is None
        steps = torch.arange(-(self.h - 1), 1, device=self.device)
        window = self.obs_data[ep[:, None], t0[:, None] + steps[None]]
        if self.lateral is None:
            state = self.model.warm_up(window, generator=self.gen)
        else:
            state = self.model.warm_up(window, generator=self.gen, lateral=self.lateral[ep, t0 - (self.h - 1)])
        if isinstance(state, dict) and "u_prev" in state:  # ``valve_delay``: the code that acted before the start
            state["u_prev"] = self.u_data[ep, t0 - 1].long()
        if full:
            self.ep, self.t, self.steps, self.window, self.state = ep, t0, torch.zeros_like(t0), window, state
        else:
            self.ep[idx], self.t[idx], self.steps[idx], self.window[idx] = ep, t0, 0, window
            if isinstance(self.state, dict):
                for k in self.state:
                    self.state[k][idx] = state[k]
            else:
                self.state[idx] = state
        return self.window

    @torch.no_grad()
    def step(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Apply valve codes ``u (B, 4)``; returns ``(window, terminated, truncated)``."""
        t_next = torch.minimum(self.t + 1, self.length[self.ep] - 1)
        driver = self.obs_data[self.ep, t_next]
        nxt, _, _ = self.model.predict(self.state, self.window[:, -1], u, driver, sample=self.sample,
                                       generator=self.gen if self.sample else None)
        self.state = self.model.advance(self.state, nxt)
        self.window = torch.cat([self.window[:, 1:], nxt[:, None]], dim=1)
        self.t = self.t + 1
        self.steps = self.steps + 1
        terminated = nxt[:, I_V] < self.v_eps
        truncated = ~terminated & (self.steps >= self.h_max)
        return self.window, terminated, truncated

    @torch.no_grad()
    def run(self, window: torch.Tensor, act: Callable[[torch.Tensor], torch.Tensor], max_steps: int
            ) -> tuple[torch.Tensor, torch.Tensor]:
        """Closed loop from ``window`` (the batch as reset): ``act(window) -> codes (B, 4)`` each step until every
        row has stopped or truncated, or ``max_steps``. Returns the predicted observations ``(B, T, 18)`` and
        whether each row was still running when it took that step ``(B, T)`` (no row restarts)."""
        obs, running = [], []
        alive = torch.ones(self.b, dtype=torch.bool, device=self.device)
        for _ in range(max_steps):
            window, term, trunc = self.step(act(window))
            obs.append(window[:, -1])
            running.append(alive.clone())
            alive &= ~(term | trunc)
            if not alive.any():
                break
        return torch.stack(obs, 1), torch.stack(running, 1)


def controller_act(controller: Controller) -> Callable[[torch.Tensor], torch.Tensor]:
    """A simulator controller acting on the newest observation of the model's windows: one act function per
    roll-out, the controller reset on its first call (one seed per row) and whenever the row count changes, so no
    state carries over from an earlier roll-out."""
    rows = -1

    def act(window: torch.Tensor) -> torch.Tensor:
        nonlocal rows
        obs = window[:, -1].cpu().numpy()
        if len(obs) != rows:
            controller.reset(np.arange(len(obs), dtype=np.uint64))
            rows = len(obs)
        return torch.as_tensor(controller.act(obs), device=window.device)

    return act
