"""A small real policy (h = 20, normalised on recorded data) and its verified bundle, shared by the deploy tests."""

import numpy as np
import pytest
import torch

from pipeline.contract import OBS_CHANNELS, WHEELS
from pipeline.deploy.bundle import write_bundle
from pipeline.deploy.pull import recorded_states
from pipeline.policy.act import Policy
from pipeline.policy.features import PER_STEP, state_dim
from pipeline.policy.nets import Actor
from tests.conftest import DBC, SIGNALS

H = 20


def slip_band_policy(mean: torch.Tensor, std: torch.Tensor, lo: float = 3.0, hi: float = 6.0, k: float = 4.0
                     ) -> Policy:
    """A hand-set actor (exact, no training) implementing a slip-band rule on the newest sample: per wheel
    ``d = v - w`` (km/h) -> increase below ``lo``, hold between, decrease above ``hi``, never code 3. ReLU pairs
    carry ``d`` through the hidden layers (``d = relu(d) - relu(-d)``). It brakes without locking, so SIL runs
    compare a closed loop that behaves like a controller."""
    actor = Actor(state_dim(H), (8, 8))
    lin = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    iv, last = OBS_CHANNELS.index("v"), (H - 1) * PER_STEP  # the newest step's normalised channels
    with torch.no_grad():
        for m in lin:
            m.weight.zero_()
            m.bias.zero_()
        for i, w in enumerate(WHEELS):
            iw = OBS_CHANNELS.index(f"w_{w}")
            for sign, unit in ((1.0, 2 * i), (-1.0, 2 * i + 1)):  # d = (x_v std_v + mean_v) - (x_w std_w + mean_w)
                lin[0].weight[unit, last + iv] = sign * std[iv]
                lin[0].weight[unit, last + iw] = -sign * std[iw]
                lin[0].bias[unit] = sign * (mean[iv] - mean[iw])
        lin[1].weight.copy_(torch.eye(8))
        for i in range(len(WHEELS)):
            d = torch.zeros(8)
            d[2 * i], d[2 * i + 1] = 1.0, -1.0
            lin[2].weight[4 * i + 1], lin[2].bias[4 * i + 1] = -k * d, k * lo  # increase: -k (d - lo)
            lin[2].weight[4 * i + 2], lin[2].bias[4 * i + 2] = k * d, -k * hi  # decrease: k (d - hi)
            lin[2].bias[4 * i + 3] = -1e3  # no_control: never
    return Policy(actor.eval(), mean, std, H)


def fixed_choice_policy(choice: tuple[int, int, int, int], decisions: str = "slip_yaw") -> Policy:
    """A real :class:`Policy` (exportable, unlike ``act.FixedChoices``) whose actor makes one fixed choice per wheel
    whatever the window: zero weights, the chosen logit's bias 1. Its actor takes no heading input, so with
    ``slip_yaw`` only the yaw guard takes the heading error (the default profile without ``heading_input``)."""
    actor = Actor(state_dim(H), (8,))
    with torch.no_grad():
        for i, c in enumerate(choice):
            actor.output_layer.bias[4 * i + c] = 1.0
    return Policy(actor.eval(), torch.zeros(len(OBS_CHANNELS)), torch.ones(len(OBS_CHANNELS)), H, decisions)


@pytest.fixture(scope="session")
def policy(episodes):
    """The slip-band policy, normalised on the recorded training episodes."""
    train = episodes[0]
    valid = torch.cat([train.obs[i, : int(n)] for i, n in enumerate(train.length)])
    return slip_band_policy(valid.mean(0), valid.std(0) + 1e-3)


@pytest.fixture(scope="session")
def states(dataset, episodes):
    return recorded_states(dataset, H, 2000)


@pytest.fixture(scope="session")
def bundle(tmp_path_factory, policy, states):
    out = tmp_path_factory.mktemp("bundle") / "b"
    write_bundle(policy, out, states, DBC, SIGNALS, {"version": 0, "note": "test"})
    return out


def window_batch(n=5, seed=0):
    return np.random.default_rng(seed).normal(size=(n, H, len(OBS_CHANNELS))).astype(np.float32)
