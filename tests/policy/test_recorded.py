"""Recorded braking steps as critic transitions: which steps, their rewards, n-step sums, augmentation."""

import pytest
import torch

from pipeline.contract import OBS_CHANNELS, reward_terms
from pipeline.dynamics.data import EpisodeSet
from pipeline.policy.features import state_features
from pipeline.policy.recorded import RecordedTransitions

I_V, I_FB = OBS_CHANNELS.index("v"), OBS_CHANNELS.index("f_brake")
I_W = [OBS_CHANNELS.index(f"w_{w}") for w in ("fl", "fr", "rl", "rr")]
H, T = 3, 12


def _data() -> EpisodeSet:
    """Two runs: the driver brakes from step 4; run 0 stops at step 9 (v < 1 km/h), run 1 is cut at step 10."""
    obs = torch.zeros(2, T, len(OBS_CHANNELS))
    v = torch.tensor([40.0, 36, 32, 28, 24, 20, 14, 8, 3, 0.5, 0.0, 0.0])
    obs[0, :, I_V] = v
    obs[1, :, I_V] = v + 10
    slip = torch.tensor([0.0, 0.15, 0.3, 1.0])  # fl in band only from the second run on
    obs[..., I_W] = obs[..., I_V, None] * (1 - slip)
    obs[1, :, I_W[0]] = obs[1, :, I_V] * 0.85
    obs[:, 4:, I_FB] = 400.0
    u = torch.randint(0, 4, (2, T, 4), generator=torch.Generator().manual_seed(0))
    return EpisodeSet(["a", "b"], obs, u, torch.tensor([T, 10]))


def _reward(obs: torch.Tensor) -> float:
    w = obs[I_W].double().numpy()
    return float(reward_terms(obs[I_V].item(), obs[OBS_CHANNELS.index("yaw_rate")].item(),
                              obs[OBS_CHANNELS.index("steer")].item(), w, 15.5, 2.68)["total"])


def test_only_moving_braking_steps_with_a_full_window_and_the_contract_reward():
    data = _data()
    rec = RecordedTransitions(data, H, 15.5, 2.68, n_step=1, gamma=0.9)
    got = sorted(zip(rec.e.tolist(), rec.t0.tolist(), strict=True))
    # braking from 4; run 0 moving up to 9 (0.5 km/h is standstill), run 1 has a next sample up to t = 8
    assert got == [(0, t) for t in range(4, 9)] + [(1, t) for t in range(4, 9)]
    for i, (e, t) in enumerate(zip(rec.e.tolist(), rec.t0.tolist(), strict=True)):
        assert rec.r[i].item() == pytest.approx(_reward(data.obs[e, t + 1]), abs=1e-5)
        u = data.u[e, t]
        assert rec.a[i] == u[0] + 4 * u[1] + 16 * u[2] + 64 * u[3]
        assert rec.terminal[i] == float(e == 0 and t == 8)  # v(9) = 0.5 km/h: the stop
        assert rec.discount[i].item() == pytest.approx(0.9)


def test_n_step_sums_end_at_the_stop_and_are_cut_at_the_recordings_end():
    data = _data()
    rec = RecordedTransitions(data, H, 15.5, 2.68, n_step=3, gamma=0.9)
    for i, (e, t) in enumerate(zip(rec.e.tolist(), rec.t0.tolist(), strict=True)):
        last = 9 if e == 0 else int(data.length[e]) - 1  # run 0 ends at its stop, run 1 at its last sample
        k = min(3, last - t)
        assert rec.k[i] == k
        want = sum(0.9 ** j * _reward(data.obs[e, t + 1 + j]) for j in range(k))
        assert rec.r[i].item() == pytest.approx(want, abs=1e-4)
        assert rec.discount[i].item() == pytest.approx(0.9 ** k)
        assert rec.terminal[i] == float(e == 0 and t + k == 9)


def test_samples_shift_both_windows_by_the_same_speed_and_reject_data_without_braking():
    data = _data()
    rec = RecordedTransitions(data, H, 15.5, 2.68, n_step=2, gamma=0.9)
    mean, std = torch.zeros(len(OBS_CHANNELS)), torch.ones(len(OBS_CHANNELS))

    def state(w):
        return state_features(w, mean, std)

    plain = rec.sample(64, torch.zeros(64), state, torch.Generator().manual_seed(1))
    s, a, r, s2, d, g = rec.sample(64, torch.full((64,), 20.0), state, torch.Generator().manual_seed(1))
    assert s.shape == s2.shape == (64, H * 22) and a.shape == r.shape == d.shape == g.shape == (64,)
    for x, x0 in ((s, plain[0]), (s2, plain[3])):  # the same transitions, speeds 20 km/h up in s and s'
        diff = (x - x0).view(64, H, 22)[..., :len(OBS_CHANNELS)]
        assert torch.allclose(diff[..., [I_V, *I_W]], torch.tensor(20.0)) and not diff[..., I_FB].any()
    assert torch.equal(r, plain[2]) and torch.equal(a, plain[1])  # the reward is the recorded one
    quiet = EpisodeSet(["q"], torch.zeros(1, T, len(OBS_CHANNELS)), torch.zeros(1, T, 4, dtype=torch.long),
                       torch.tensor([T]))
    with pytest.raises(ValueError, match="no braking step"):
        RecordedTransitions(quiet, H, 15.5, 2.68)
