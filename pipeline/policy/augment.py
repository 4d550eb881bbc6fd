"""Speed augmentation (paper Algorithm 1): add ``v_aug`` to the vehicle- and wheel-speed histories of a state.

The model only knows 40 km/h stops; shifting v and every w by the same amount makes the policy see 30-100 km/h
while the slip a wheel has (``1 - w/v``) changes only by the shift's share of the speed — a state the policy
must learn to read at any speed.
"""

from __future__ import annotations

import torch

from pipeline.contract import OBS_CHANNELS, WHEEL_SPEED_CHANNELS

SPEED_IDX = torch.tensor([OBS_CHANNELS.index(c) for c in ("v", *WHEEL_SPEED_CHANNELS)])


def augment(window: torch.Tensor, v_aug: torch.Tensor) -> torch.Tensor:
    """``window (B, h, 18)`` with ``v_aug (B,)`` km/h added to v and the four wheel speeds (a new tensor)."""
    out = window.clone()
    out[..., SPEED_IDX] += v_aug[:, None, None]
    return out
