"""The policy's input features: the normalised window and the slip of every wheel at every step."""

import numpy as np
import pytest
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
from pipeline.sim.controllers import make_controller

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


def test_slip_preserving_augmentation_keeps_every_slip_and_the_reward_they_earn():
    """``scale`` moves a 40 km/h stop to 30-100 km/h without changing any wheel's slip: the critic's slip
    features and the reward's slip band (computed on the recorded speeds) agree; ``shift`` does not, and makes
    negative speeds near standstill."""
    from pipeline.policy.reward import reward_terms, slip

    gen = torch.Generator().manual_seed(1)
    x = torch.rand(64, 5, len(OBS_CHANNELS), generator=gen)
    x[..., I_V] = 2.0 + 38.0 * x[..., I_V]
    x[..., I_W] = x[..., I_V:I_V + 1] * (1.0 - 0.3 * torch.rand(64, 5, 4, generator=gen))
    v_aug = torch.linspace(-10.0, 60.0, 64)
    scaled = augment(x, v_aug, "scale")
    assert torch.allclose(slip(scaled), slip(x), atol=1e-5)
    assert torch.allclose(scaled[..., I_V], x[..., I_V] * (1 + v_aug / 40.0)[:, None])
    assert (scaled[..., [I_V, *I_W]] > 0).all()
    r = reward_terms(x[:, -1], 15.5, 2.68)["slip"]
    assert torch.equal(reward_terms(scaled[:, -1], 15.5, 2.68)["slip"], r)
    assert torch.allclose(state_features(scaled, torch.zeros(18), torch.ones(18)).view(64, 5, PER_STEP)[..., 18:],
                          state_features(x, torch.zeros(18), torch.ones(18)).view(64, 5, PER_STEP)[..., 18:],
                          atol=1e-4)
    shifted = augment(x, v_aug, "shift")
    assert not torch.allclose(slip(shifted), slip(x), atol=1e-2)
    assert (shifted[..., I_V] < 0).any()


def test_floored_input_scales_keep_a_curve_and_a_fast_stop_within_a_few_units():
    """Straight 40 km/h data have a steering std of ~0.001 rad: with the data's own scales a 40 m curve's window
    sits hundreds of units out; with the floored scales every channel of a 30 km/h curve and of a 100 km/h stop
    stays within 5."""
    from pipeline.policy.features import input_scales
    from pipeline.sim.runner import run_episodes
    from pipeline.sim.scenarios import make_episode

    specs = [make_episode("high_adhesion_straight", 40.0, seed=s) for s in (1, 2)]
    data = torch.from_numpy(run_episodes(specs, make_controller("abs")).frames[:, ::2].reshape(-1, 18)).float()
    mean, std = data.mean(0), data.std(0).clamp_min(1e-3)
    tests = [make_episode("high_adhesion_curve", seed=1), make_episode("split_friction_curve", seed=1),
             make_episode("high_adhesion_straight", 100.0, seed=1)]
    tr = run_episodes(tests, make_controller("abs"))
    windows = torch.cat([torch.from_numpy(tr.frames[i, :tr.n_frames[i]:2]).float() for i in range(len(tests))])
    raw = ((windows - mean) / std).abs().max()
    m, s = input_scales(mean, std, "floored")
    floored = ((windows - m) / s).abs().max()
    assert raw > 100.0 and floored < 5.0
    with pytest.raises(ValueError, match="unknown input scales"):
        input_scales(mean, std, "raw")
