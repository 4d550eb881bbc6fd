"""A dynamics "model" that replays recorded episodes, for tests of the closed-loop comparisons: whatever the
controller does, its episodes are the recordings, so every model-minus-recording figure must be zero."""

from __future__ import annotations

import torch


class Replay:
    """A dynamics "model" that knows the car's recorded episodes and replays them (ignores the valve codes): the
    model-vs-car gap must then be zero. The state is (episode, step), found by matching the start window."""

    def __init__(self, obs: torch.Tensor, h: int) -> None:
        self.obs, self.h = obs, h

    def warm_up(self, window, generator=None):
        rows = []
        for w in window:
            for e in range(len(self.obs)):
                for t in range(self.h - 1, self.obs.shape[1]):
                    if torch.equal(self.obs[e, t - self.h + 1:t + 1], w):
                        rows.append((e, t))
                        break
                else:
                    continue
                break
        return torch.tensor(rows)

    def predict(self, state, obs, u, driver_next, sample=False, generator=None):
        t = torch.clamp(state[:, 1] + 1, max=self.obs.shape[1] - 1)
        nxt = self.obs[state[:, 0], t]
        return nxt, nxt, torch.zeros_like(nxt)

    def advance(self, state, nxt):
        return state + torch.tensor([0, 1])
