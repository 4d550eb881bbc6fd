"""The policy's input features: the normalised window and the slip of every wheel at every step."""

import numpy as np
import torch

from pipeline.contract import OBS_CHANNELS, WHEEL_SPEED_CHANNELS, WHEELS, slip_ratio
from pipeline.policy.augment import augment
from pipeline.policy.features import (
    CAR_CHANNELS,
    PER_STEP,
    SLIP_SCALE,
    state_dim,
    state_features,
    wheel_index,
    wheel_views,
)

I_V = OBS_CHANNELS.index("v")
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]


def _window(v, w, h=3):
    x = torch.zeros(1, h, len(OBS_CHANNELS))
    x[..., I_V] = v
    x[..., I_W] = torch.tensor(w, dtype=torch.float32)
    return x


def test_layout_is_normalised_channels_then_slip_per_step():
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(5, 4, len(OBS_CHANNELS), generator=gen) * 50 + 2
    mean, std = torch.rand(len(OBS_CHANNELS), generator=gen), torch.rand(len(OBS_CHANNELS), generator=gen) + 0.5
    f = state_features(x, mean, std)
    assert f.shape == (5, state_dim(4)) == (5, 4 * PER_STEP)
    per_step = f.view(5, 4, PER_STEP)
    assert torch.allclose(per_step[..., :len(OBS_CHANNELS)], (x - mean) / std)
    eta = slip_ratio(x[..., I_V].numpy(), x[..., I_W].numpy())
    assert np.allclose(per_step[..., len(OBS_CHANNELS):].numpy(), np.clip(eta, -0.5, 1.5) * SLIP_SCALE, atol=1e-5)


def test_slip_band_is_one_unit_locked_wheel_is_clipped_standstill_is_zero():
    f = state_features(_window(40.0, [36.0, 32.0, 0.0, 100.0]), torch.zeros(18), torch.ones(18)).view(3, PER_STEP)
    assert torch.allclose(f[-1, 18:], torch.tensor([1.0, 2.0, 10.0, -5.0]))  # slip 0.1, 0.2, 1 (locked), -1.5 -> -0.5
    still = state_features(_window(0.5, [0.0] * 4), torch.zeros(18), torch.ones(18)).view(3, PER_STEP)
    assert torch.equal(still[:, 18:], torch.zeros(3, 4))


def test_speed_augmentation_shifts_the_slip_the_policy_sees_by_the_speed_share():
    x = _window(40.0, [36.0] * 4)  # slip 0.1 at 40 km/h
    seen = state_features(augment(x, torch.tensor([40.0])), torch.zeros(18), torch.ones(18)).view(3, PER_STEP)
    assert torch.allclose(seen[:, 18:], torch.full((3, 4), SLIP_SCALE * (1 - 76 / 80)))  # 4 km/h of 80 = 0.05


def test_each_wheel_view_holds_the_cars_channels_and_only_its_own_speed_pressure_and_slip():
    h = 3
    f = torch.arange(2 * state_dim(h), dtype=torch.float32).view(2, state_dim(h))  # every feature its own value
    views = wheel_views(f, wheel_index())
    per = len(CAR_CHANNELS) + 3
    assert views.shape == (2, 4, h * per)
    steps = f.view(2, h, PER_STEP)
    for i, w in enumerate(WHEELS):
        got = views[:, i].view(2, h, per)
        assert torch.equal(got[..., :len(CAR_CHANNELS)], steps[..., [OBS_CHANNELS.index(c) for c in CAR_CHANNELS]])
        own = [OBS_CHANNELS.index(f"w_{w}"), OBS_CHANNELS.index(f"p_{w}"), len(OBS_CHANNELS) + i]
        assert torch.equal(got[..., len(CAR_CHANNELS):], steps[..., own])  # oldest step first, like the input
    assert set(CAR_CHANNELS) == set(OBS_CHANNELS) - {c for c in OBS_CHANNELS if c[:2] in ("w_", "p_")}
