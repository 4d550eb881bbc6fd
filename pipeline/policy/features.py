"""The policy's input: the normalised h-step window, flattened, plus every wheel's slip at every step.

The rule, the ABS and the reward's slip band all act on ``eta_i = 1 - w_i / v``; a ReLU network fed only the
normalised speeds has to learn that ratio (a 0.1-wide band at any speed from 30 to 100 km/h) before it can
learn when to act on it. Handing it the slip per step and wheel (scaled by ``SLIP_SCALE`` so that the band is
one unit wide, clipped to ``SLIP_CLIP``) puts the quantity the controllers act on in the input.
The computation is plain tensor arithmetic, so the deployment exports (TorchScript, ONNX) carry it in their graph.
"""

from __future__ import annotations

import torch

from pipeline.contract import OBS_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS, WHEELS
from pipeline.policy.reward import slip

V_EPS_KMH = 1.0  #: below this speed the slip is 0 (the contract's standstill)
SLIP_SCALE = 10.0  #: slip 0.1 -> 1 unit
SLIP_CLIP = (-0.5, 1.5)  #: slip range kept (a locked wheel is 1; spinning up past the car is negative)
PER_STEP = len(OBS_CHANNELS) + len(WHEEL_SPEED_CHANNELS)  #: input features per step of the window
#: channels every wheel sees (the car's motion, the driver); the rest belong to one wheel each
CAR_CHANNELS: tuple[str, ...] = tuple(c for c in OBS_CHANNELS if c not in (*WHEEL_SPEED_CHANNELS, *PRESSURE_CHANNELS))


SCALES = ("data", "floored")
#: the smallest std (contract units) the policy divides a channel by under ``floored`` input scales: a change the
#: size of a 30-100 km/h stop, a 40 m curve at 30 km/h or a driver's pedal is then a few units, not thousands
#: (straight-line data have a steering std of ~0.001 rad: a curve's 1 rad sat ~1600 sigma out)
STD_FLOOR: dict[str, float] = {
    "v": 25.0, **{c: 25.0 for c in WHEEL_SPEED_CHANNELS}, "ax": 3.0, "ay": 2.0, "az": 1.0, "pitch_rate": 0.05,
    "roll_rate": 0.05, "yaw_rate": 0.1, **{c: 3.0 for c in PRESSURE_CHANNELS}, "f_brake": 100.0, "f_acc": 50.0,
    "steer": 0.3,
}


def input_scales(mean: torch.Tensor, std: torch.Tensor, kind: str = "data") -> tuple[torch.Tensor, torch.Tensor]:
    """The per-channel ``(mean, std)`` the policy normalises with: the training data's own (``data``, the paper's)
    or with every std raised to at least ``STD_FLOOR`` (``floored``, the default profile)."""
    if kind == "data":
        return mean, std
    if kind != "floored":
        raise ValueError(f"unknown input scales {kind!r}; known: {', '.join(SCALES)}")
    floor = torch.tensor([STD_FLOOR[c] for c in OBS_CHANNELS], dtype=std.dtype, device=std.device)
    return mean, torch.maximum(std, floor)


HEADING_SCALE_RAD = 0.01  #: heading error per input unit (rad; 0.57 deg)
HEADING_CLIP = 20.0  #: input units kept either side (11.5 deg)


def state_dim(h: int, heading: bool = False) -> int:
    """Width of the network input for an ``h``-step window (and the heading error, when the policy takes it)."""
    return h * PER_STEP + int(heading)


def state_features(window: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
                   heading: torch.Tensor | None = None) -> torch.Tensor:
    """``(B, h * 22)`` from ``window (B, h, 18)`` in contract units and the per-channel ``mean``/``std``; with
    ``heading (B,)`` (rad: the heading error integrated since the brake onset, ``reward.Heading``) one more
    column, ``heading / HEADING_SCALE_RAD`` clipped to ``HEADING_CLIP`` — what a 0.4 s window cannot show."""
    scaled = slip(window, V_EPS_KMH).clamp(*SLIP_CLIP) * SLIP_SCALE
    x = torch.cat([(window - mean) / std, scaled], dim=-1).flatten(1)
    if heading is None:
        return x
    return torch.cat([x, (heading / HEADING_SCALE_RAD).clamp(-HEADING_CLIP, HEADING_CLIP)[:, None].to(x)], dim=1)


def input_layout() -> dict:
    """How the input is built, for reimplementations (the deployment bundle's ``normalisation.json``)."""
    return {"per_step": [f"({c} - mean) / std" for c in OBS_CHANNELS]
            + [f"clip(1 - {w} / v, {SLIP_CLIP[0]}, {SLIP_CLIP[1]}) * {SLIP_SCALE:g} (0 when v <= {V_EPS_KMH:g} km/h)"
               for w in WHEEL_SPEED_CHANNELS],
            "order": "oldest step first, flattened step by step",
            "heading": f"policies with heading_input: one last input, clip(heading / {HEADING_SCALE_RAD:g} rad, "
                       f"-{HEADING_CLIP:g}, {HEADING_CLIP:g}); heading = sum over the episode's samples of "
                       "(yaw_rate - v/3.6 tan(steer / steering_ratio) / wheelbase) * 0.02 s"}


def wheel_index() -> torch.Tensor:
    """``(4, 13)`` positions within one step's features that make up each wheel's view: the car's channels, then
    the wheel's own speed, pressure and slip."""
    car = [OBS_CHANNELS.index(c) for c in CAR_CHANNELS]
    own = [[OBS_CHANNELS.index(f"w_{w}"), OBS_CHANNELS.index(f"p_{w}"), len(OBS_CHANNELS) + i]
           for i, w in enumerate(WHEELS)]
    return torch.tensor([car + own[i] for i in range(len(WHEELS))])


def wheel_views(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Each wheel's view ``(B, 4, h * 13)`` of the input ``x (B, h * 22)`` (``index`` from :func:`wheel_index`),
    oldest step first."""
    steps = x.unflatten(1, (-1, PER_STEP))[:, :, index]  # (B, h, 4, 13)
    return steps.permute(0, 2, 1, 3).flatten(2)
