"""Gymnasium interface to the simulator: the paper's MDP on the test car.

Observation: the last ``h`` measured observations ``(h, 18)`` (contract channel order, float32), the paper's
stacked state ``s_t``. Action: ``MultiDiscrete([4, 4, 4, 4])`` valve codes per wheel (fl, fr, rl, rr). Reward:
the data contract's (speed, yaw and slip-band terms, on the observation after the step; per term in ``info``).
An episode starts ``h`` control steps before brake onset (so the first window holds real cruising data) and
terminates when the measured speed falls below ``v_eps`` after onset; it is truncated at ``max_steps``.

``BrakingVectorEnv`` steps ``num_envs`` episodes in one simulator batch, with next-step autoreset.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from pipeline.contract import (
    DT_CONTROL,
    N_VALVE_CODES,
    OBS_CHANNELS,
    REWARD_BETAS,
    WHEEL_SPEED_CHANNELS,
    WHEELS,
    reward_terms,
)
from pipeline.sim.scenarios import IN_DISTRIBUTION, EpisodeSpec, make_episode
from pipeline.sim.simulator import BrakingSim, SimConfig

I_V = OBS_CHANNELS.index("v")
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]
I_YAW, I_STEER = OBS_CHANNELS.index("yaw_rate"), OBS_CHANNELS.index("steer")

EpisodeSampler = Callable[[np.random.Generator], EpisodeSpec]


def default_sampler(scenarios: Sequence[str] = IN_DISTRIBUTION, speed_kmh: tuple[float, float] = (30.0, 100.0)
                    ) -> EpisodeSampler:
    """Episodes uniformly over ``scenarios`` and a speed range (km/h), each with its own noise seed."""

    def sample(rng: np.random.Generator) -> EpisodeSpec:
        name = scenarios[int(rng.integers(len(scenarios)))]
        return make_episode(name, float(rng.uniform(*speed_kmh)), seed=int(rng.integers(2**31)))

    return sample


class BrakingBatch:
    """A batch of ``n`` simulated stops as h-step observation windows: the batch, rewards and termination.

    What the single and the vector Gymnasium envs share, and what other loops drive directly
    (``pipeline.policy.sim_env``): ``reset_all``/``reset_rows`` start episodes whose pre-roll fills one window,
    ``step(actions (n, 4))`` returns (window, reward, terminated, truncated, info); ``window`` (n, h, 18) and
    ``steps`` are public state.
    """

    def __init__(self, n: int, h: int, sampler: EpisodeSampler, config: SimConfig | None, max_steps: int,
                 v_eps_kmh: float) -> None:
        self.n, self.h, self.sampler, self.max_steps, self.v_eps = n, h, sampler, max_steps, v_eps_kmh
        self.sim = BrakingSim(config)
        self.car = self.sim.car
        self.single_obs_space = gym.spaces.Box(-np.inf, np.inf, shape=(h, len(OBS_CHANNELS)), dtype=np.float32)
        self.single_act_space = gym.spaces.MultiDiscrete([N_VALVE_CODES] * len(WHEELS))

    def _spec(self, rng: np.random.Generator) -> EpisodeSpec:
        spec = self.sampler(rng)
        return replace(spec, t_brake_s=self.h * DT_CONTROL)  # pre-roll fills exactly one window

    def reset_all(self, rng: np.random.Generator) -> np.ndarray:
        obs = self.sim.reset([self._spec(rng) for _ in range(self.n)])
        self.window = np.repeat(obs[:, None, :], self.h, axis=1).astype(np.float32)
        self.steps = np.zeros(self.n, dtype=np.int64)
        return self.window.copy()

    def reset_rows(self, idx: np.ndarray, rng: np.random.Generator) -> None:
        obs = self.sim.reset_rows(idx, [self._spec(rng) for _ in idx])
        self.window[idx] = np.repeat(obs[:, None, :], self.h, axis=1)
        self.steps[idx] = 0

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        obs = self.sim.step(np.asarray(actions).reshape(self.n, len(WHEELS)))
        self.window = np.roll(self.window, -1, axis=1)
        self.window[:, -1] = obs
        self.steps += 1
        terms = reward_terms(obs[:, I_V], obs[:, I_YAW], obs[:, I_STEER], obs[:, I_W], self.car.steering_ratio,
                             self.car.wheelbase_m, REWARD_BETAS, self.v_eps)
        braking = self.steps > self.h
        terminated = braking & (obs[:, I_V] < self.v_eps)
        truncated = ~terminated & (self.steps >= self.max_steps)
        info = {f"reward_{k}": v for k, v in terms.items() if k != "total"}
        return self.window.copy(), terms["total"].astype(np.float64), terminated, truncated, info


class BrakingEnv(gym.Env):
    """One braking episode at a time (``gymnasium.Env``)."""

    metadata = {"render_modes": []}

    def __init__(self, h: int = 20, sampler: EpisodeSampler | None = None, config: SimConfig | None = None,
                 max_steps: int = 1000, v_eps_kmh: float = 1.0) -> None:
        self.core = BrakingBatch(1, h, sampler or default_sampler(), config, max_steps, v_eps_kmh)
        self.observation_space = self.core.single_obs_space
        self.action_space = self.core.single_act_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if options and "episode" in options:
            self.core.sampler = lambda _rng, spec=options["episode"]: spec
        return self.core.reset_all(self.np_random)[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, rew, term, trunc, info = self.core.step(np.asarray(action)[None])
        return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), {k: float(v[0]) for k, v in info.items()}


class BrakingVectorEnv(VectorEnv):
    """``num_envs`` braking episodes in one simulator batch; next-step autoreset (Gymnasium's default)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, h: int = 20, sampler: EpisodeSampler | None = None,
                 config: SimConfig | None = None, max_steps: int = 1000, v_eps_kmh: float = 1.0) -> None:
        self.num_envs = num_envs
        self.core = BrakingBatch(num_envs, h, sampler or default_sampler(), config, max_steps, v_eps_kmh)
        self.single_observation_space = self.core.single_obs_space
        self.single_action_space = self.core.single_act_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)
        self._autoreset[:] = False
        return self.core.reset_all(self.np_random), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        obs, rew, term, trunc, info = self.core.step(actions)
        done_before = np.flatnonzero(self._autoreset)
        if done_before.size:
            self.core.reset_rows(done_before, self.np_random)
            obs[done_before] = self.core.window[done_before]
            rew[done_before], term[done_before], trunc[done_before] = 0.0, False, False
            for v in info.values():
                v[done_before] = 0.0
        self._autoreset = term | trunc
        return obs, rew, term, trunc, info
