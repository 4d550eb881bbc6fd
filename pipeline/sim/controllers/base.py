"""The controller interface, the three simple controllers of the paper's data collection, and held random ones."""

from __future__ import annotations

import numpy as np

from pipeline.contract import OBS_CHANNELS, WHEEL_SPEED_CHANNELS, Valve, slip_ratio
from pipeline.sim import noise

I_V = OBS_CHANNELS.index("v")
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]
V_EPS_KMH = 1.0


class Controller:
    """Maps the latest measured observation ``(B, 18)`` to valve codes ``(B, 4)``; may keep state."""

    name = "controller"

    def reset(self, seeds: np.ndarray) -> None:
        """Start a new batch of episodes (one seed each)."""
        self.seeds = np.asarray(seeds, dtype=np.uint64)
        self.n = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class NoControl(Controller):
    """Code 3 on every wheel: pressure follows the master cylinder (the car without ABS)."""

    name = "no_control"

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.full((obs.shape[0], 4), int(Valve.NO_CONTROL), dtype=np.int64)


class RuleController(Controller):
    """The paper's data-collection rule (Section "Data Collection") on measured slip ``eta = 1 - w/v``.

    ``eta < 0.03`` → no control (3); ``< 0.1`` → increase (1); ``< 0.2`` → hold (0); else decrease (2).

    Not the paper's, for studies of what the valve codes can do (``bench/rule_family.py``): other ``thresholds``
    (dimensionless slip), and ``anticipation`` (in 20 ms control steps): the rule then acts on the slip
    extrapolated that many steps ahead, ``eta + anticipation * (eta - eta_previous)``. The defaults are the
    paper's rule.
    """

    name = "rule"

    def __init__(self, thresholds: tuple[float, float, float] = (0.03, 0.1, 0.2), anticipation: float = 0.0) -> None:
        if not 0.0 <= thresholds[0] < thresholds[1] < thresholds[2]:
            raise ValueError(f"rule thresholds must rise from >= 0, got {thresholds}")
        self.thresholds, self.anticipation = tuple(thresholds), float(anticipation)

    def reset(self, seeds: np.ndarray) -> None:
        super().reset(seeds)
        self.previous: np.ndarray | None = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        eta = slip_ratio(obs[:, I_V], obs[:, I_W], V_EPS_KMH)
        ahead = eta if self.previous is None else eta + self.anticipation * (eta - self.previous)
        self.previous = eta
        t1, t2, t3 = self.thresholds
        return np.select([ahead < t1, ahead < t2, ahead < t3], [Valve.NO_CONTROL, Valve.INCREASE, Valve.HOLD],
                         Valve.DECREASE).astype(np.int64)


class RandomController(Controller):
    """Uniform random code per wheel and step, reproducible from the episode seed (counter-based draws)."""

    name = "random"

    def act(self, obs: np.ndarray) -> np.ndarray:
        u = noise.integers(self.seeds, self.n, 4, 4, stream=7)
        self.n += 1
        return u


class RandomHoldController(Controller):
    """A uniform random code per wheel, each held for a uniform random ``HOLD_STEPS`` steps (0.1–0.5 s at 50 Hz),
    reproducible from the episode seed. Unlike ``random`` (a new code every step, so the pressure never stays
    released or built up for long) it shows the model sustained releases and holds while the driver brakes."""

    name = "random_hold"
    HOLD_STEPS = (5, 25)  #: inclusive range of steps a drawn code is kept
    together = False  #: one draw for all four wheels (``random_hold_all``) instead of one per wheel

    def reset(self, seeds: np.ndarray) -> None:
        super().reset(seeds)
        self.code = np.zeros((len(self.seeds), 4), dtype=np.int64)
        self.left = np.zeros((len(self.seeds), 4), dtype=np.int64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        lo, hi = self.HOLD_STEPS
        k = 1 if self.together else 4
        new = self.left <= 0
        code = noise.integers(self.seeds, self.n, k, 4, stream=8)
        hold = lo + noise.integers(self.seeds, self.n, k, hi - lo + 1, stream=9)
        self.code = np.where(new, code, self.code)  # together: the (B, 1) draws broadcast over the wheels
        self.left = np.where(new, hold, self.left) - 1
        self.n += 1
        return self.code.copy()


class RandomHoldAllController(RandomHoldController):
    """``random_hold`` with one draw for all four wheels: the same code, held 0.1–0.5 s, on every wheel — so the
    logs also show all four pressures released (or held) together while the driver brakes, which wheel-by-wheel
    draws almost never do (one in 256 holds)."""

    name = "random_hold_all"
    together = True
