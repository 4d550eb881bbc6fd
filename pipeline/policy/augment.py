"""Speed augmentation (paper Algorithm 1): the vehicle- and wheel-speed histories of a state as if the stop ran
at another speed.

The model only knows 40 km/h stops. ``shift`` (the paper's): add ``v_aug`` to v and every w — the slip a wheel has
(``1 - w/v``) then changes with the shift's share of the speed while the reward is computed on the recorded
speeds, so the critic sees a slip that the reward does not, and near standstill a negative shift makes negative
speeds. ``scale`` (the default profile): multiply v and every w by ``1 + v_aug / REF_KMH`` (``v_aug`` in
[-10, 60] km/h at the 40 km/h of the data: the speeds of a 30-100 km/h stop): every slip, and so the reward's slip
band and the inner loop of slip decisions (``decisions.py``), stays what it was, and no speed turns negative.
"""

from __future__ import annotations

import torch

from pipeline.contract import OBS_CHANNELS, WHEEL_SPEED_CHANNELS

SPEED_IDX = torch.tensor([OBS_CHANNELS.index(c) for c in ("v", *WHEEL_SPEED_CHANNELS)])


MODES = ("shift", "scale")
REF_KMH = 40.0  #: the speed ``scale`` refers ``v_aug`` to (the campaign's braking speed)


def augment(window: torch.Tensor, v_aug: torch.Tensor, mode: str = "shift") -> torch.Tensor:
    """``window (B, h, 18)`` with its speeds moved by ``v_aug (B,)`` km/h (a new tensor): added to v and the four
    wheel speeds (``shift``), or all five multiplied by ``1 + v_aug / REF_KMH`` (``scale``)."""
    out = window.clone()
    if mode == "shift":
        out[..., SPEED_IDX] += v_aug[:, None, None]
    elif mode == "scale":
        out[..., SPEED_IDX] *= (1.0 + v_aug / REF_KMH)[:, None, None]
    else:
        raise ValueError(f"unknown augmentation mode {mode!r}; known: {', '.join(MODES)}")
    return out
