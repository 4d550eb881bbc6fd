"""The discrete SAC math against brute force and on problems with known answers."""

import itertools
import math

import pytest
import torch

from pipeline.contract import joint_action, reward_terms
from pipeline.policy.augment import augment
from pipeline.policy.buffer import ReplayBuffer
from pipeline.policy.features import state_dim
from pipeline.policy.nets import NETS, joint_log_probs
from pipeline.policy.reward import reward_terms as torch_reward
from pipeline.policy.sac import SAC, SACParams

S = state_dim(1)  #: the networks read h-step windows of features; the toy problems use one step


def _states(n: int, channel: int) -> torch.Tensor:
    """``n`` copies of a toy state: feature ``channel`` (one of the car's channels, which every wheel sees) set."""
    s = torch.zeros(n, S)
    s[:, channel] = 1.0
    return s


def test_joint_distribution_equals_brute_force_over_256_actions():
    logits = torch.randn(3, 4, 4)
    lp = torch.log_softmax(logits, -1)
    joint = joint_log_probs(logits)
    for codes in itertools.product(range(4), repeat=4):
        a = int(joint_action(torch.tensor(codes).numpy()))
        want = sum(lp[:, w, c] for w, c in enumerate(codes))
        assert torch.allclose(joint[:, a], want, atol=1e-6)
    assert torch.allclose(joint.exp().sum(-1), torch.ones(3), atol=1e-5)
    # joint entropy = sum of the per-wheel entropies
    h_joint = -(joint.exp() * joint).sum(-1)
    h_wheels = -(lp.exp() * lp).sum(-1).sum(-1)
    assert torch.allclose(h_joint, h_wheels, atol=1e-5)


def test_soft_value_and_target_by_brute_force():
    torch.manual_seed(0)
    agent = SAC(S, SACParams(hidden=(16,)))
    s = torch.randn(4, S)
    probs, logp = agent.policy(s)
    q = torch.min(agent.q1_target(s), agent.q2_target(s))
    brute = torch.stack([sum(probs[i, a] * (q[i, a] - agent.alpha * logp[i, a]) for a in range(256))
                         for i in range(4)])
    assert torch.allclose(agent.soft_value(s, agent.q1_target, agent.q2_target), brute.detach(), atol=1e-4)


def _bandit_reward(a: torch.Tensor, best: int) -> torch.Tensor:
    """Per wheel 0.2 for the code of ``best``, and 0.2 more when front-left and front-right both match (a left/right
    interaction): 1.0 only for ``best`` itself, within what the second-order critic can represent exactly."""
    codes = torch.stack([(a // 4 ** i) % 4 for i in range(4)], -1)
    target = torch.tensor([(best // 4 ** i) % 4 for i in range(4)])
    match = codes == target
    return 0.2 * match.sum(-1) + 0.2 * (match[:, 0] & match[:, 1])


def _bandit(best: int, steps: int, fraction: float = 0.3, net: str = "joint"):
    """One-step episodes (terminal), reward :func:`_bandit_reward`: uniquely best joint action ``best``."""
    torch.manual_seed(1)
    agent = SAC(S, SACParams(hidden=(64, 64), lr=3e-3, target_entropy_fraction=fraction, init_alpha=0.05, net=net))
    gen = torch.Generator().manual_seed(0)
    for _ in range(steps):
        s = _states(512, 0)
        a = torch.randint(0, 256, (512,), generator=gen)
        r = _bandit_reward(a, best)
        agent.update(s, a, r, s, torch.ones(512))
    return agent


@pytest.mark.parametrize("net", NETS)  # the shared wheel network tells the wheels apart by their offsets
def test_bandit_learns_the_one_rewarded_joint_action(net):
    best = int(joint_action(torch.tensor([2, 0, 1, 3]).numpy()))
    agent = _bandit(best, 250, net=net)
    with torch.no_grad():
        probs, _ = agent.policy(_states(1, 0))
    assert int(probs.argmax()) == best and float(probs[0, best]) > 0.3
    assert agent.act(_states(1, 0), deterministic=True).tolist() == [[2, 0, 1, 3]]
    # the terminal Q of the best action approaches its reward (no bootstrap at a terminal)
    assert float(agent.q1(_states(1, 0)).detach()[0, best]) == pytest.approx(1.0, abs=0.15)


@pytest.mark.parametrize("fraction,rises", [(0.999, True), (0.01, False)])
def test_temperature_moves_towards_the_target_entropy(fraction, rises):
    torch.manual_seed(3)
    agent = SAC(S, SACParams(hidden=(16,), lr=1e-2, target_entropy_fraction=fraction, init_alpha=0.1))
    agent.actor.output_layer.reset_parameters()  # a new actor is exactly uniform (nets.Actor): make it near-uniform
    _, logp = agent.policy(_states(1, 0))
    entropy = float(-(logp.exp() * logp).sum())
    assert 0.01 * math.log(256) < entropy < 0.999 * math.log(256)  # a fresh, near-uniform policy: between both
    s = _states(64, 0)
    for _ in range(20):
        agent.update(s, torch.zeros(64, dtype=torch.long), torch.zeros(64), s, torch.ones(64))
    assert (agent.alpha.item() > 0.1) == rises


def test_two_state_chain_bootstraps_through_time_and_not_through_terminals():
    # s0 --any--> s1 (r=0), s1 --any--> end (r=1, terminal): Q(s0) ~ gamma * V(s1), V(s1) ~ 1 + entropy bonus
    torch.manual_seed(2)
    p = SACParams(hidden=(32, 32), lr=3e-3, gamma=0.9, init_alpha=1e-3, target_entropy_fraction=0.05, tau=0.05)
    agent = SAC(S, p)
    s0, s1 = _states(128, 0), _states(128, 5)  # channels v and ax
    gen = torch.Generator().manual_seed(1)
    for _ in range(400):
        a = torch.randint(0, 256, (128,), generator=gen)
        agent.update(torch.cat([s0, s1]), torch.cat([a, a]), torch.cat([torch.zeros(128), torch.ones(128)]),
                     torch.cat([s1, s1]), torch.cat([torch.zeros(128), torch.ones(128)]))
    q0 = float(agent.q1(s0[:1]).mean())
    q1 = float(agent.q1(s1[:1]).mean())
    assert q1 == pytest.approx(1.0, abs=0.1) and q0 == pytest.approx(0.9 * q1, abs=0.1)


def test_torch_reward_equals_the_contract_reward():
    import numpy as np

    obs = torch.rand(50, 18) * 40
    obs[:, 10] = torch.randn(50) * 0.2  # yaw rate
    obs[:, 17] = torch.randn(50) * 0.5  # steer
    got = torch_reward(obs, 15.5, 2.68)
    o = obs.numpy().astype(np.float64)
    want = reward_terms(o[:, 0], o[:, 10], o[:, 17], o[:, 1:5], 15.5, 2.68)
    for k in ("speed", "yaw", "slip", "total"):
        assert np.allclose(got[k].numpy(), want[k], atol=1e-4), k


def test_augmentation_shifts_speeds_only():
    w = torch.rand(3, 20, 18) * 30 + 10
    out = augment(w, torch.tensor([0.0, 20.0, 50.0]))
    assert torch.equal(out[0], w[0])
    assert torch.allclose(out[2, :, 0] - w[2, :, 0], torch.full((20,), 50.0))
    assert torch.allclose(out[1, :, 1:5] - w[1, :, 1:5], torch.full((20, 4), 20.0))
    assert torch.equal(out[:, :, 5:], w[:, :, 5:])  # accelerations, rates, pressures, driver: untouched
    # the speed difference a slipping wheel shows (v - w, km/h) is kept exactly
    assert torch.allclose(out[..., 0:1] - out[..., 1:5], w[..., 0:1] - w[..., 1:5], atol=1e-4)


def test_replay_buffer_wraps_and_samples_what_was_stored():
    buf = ReplayBuffer(10, 3)
    for k in range(4):
        s = torch.full((4, 3), float(k))
        buf.add(s, torch.full((4,), k), torch.full((4,), float(k)), s + 1, torch.zeros(4), torch.full((4,), 0.5 * k))
    assert buf.size == 10 and buf.pos == 6
    s, a, r, s2, d, g = buf.sample(100, torch.Generator().manual_seed(0))
    assert torch.equal(s[:, 0], r) and torch.equal(s2, s + 1) and set(a.tolist()) <= {1, 2, 3}
    assert torch.equal(g, 0.5 * r) and not d.any()
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(5, 3).sample(1)


@pytest.mark.parametrize(("n_step", "recorded_share"), [(1, 0.0), (4, 0.0), (2, 0.5)])
def test_training_loop_runs_in_the_model_env_and_logs_every_term(tmp_path, n_step, recorded_share):
    from pipeline.dynamics.data import EpisodeSet
    from pipeline.dynamics.env import ModelEnv
    from pipeline.dynamics.model import DynamicsModel, ModelConfig
    from pipeline.policy.train import PolicyTrainParams, train_policy

    t = 60
    obs = torch.zeros(4, t, 18)
    obs[..., 0] = torch.linspace(40, 0, t)
    obs[..., 1:5] = obs[..., :1] * 0.9
    obs[..., 15] = 400.0
    data = EpisodeSet(["a", "b", "c", "d"], obs, torch.full((4, t, 4), 3), torch.full((4,), t))
    model = DynamicsModel(ModelConfig(h=4, hidden=8, fc=(8,), dropout=0.0)).eval()
    env = ModelEnv(model, data, 4, batch=8, h_max=20, seed=0)
    norm = {"obs_mean": torch.zeros(18), "obs_std": torch.ones(18) * 10}
    tp = PolicyTrainParams(envs=8, iterations=40, warmup_iterations=10, eval_every=20, buffer=1000, n_step=n_step,
                           recorded_share=recorded_share)
    agent, recs = train_policy(env, norm, 15.5, 2.68, tp, SACParams(hidden=(16,), batch=32), progress=False,
                               recorded=data)
    if recorded_share:
        with pytest.raises(ValueError, match="needs the recorded episodes"):
            train_policy(env, norm, 15.5, 2.68, tp, SACParams(hidden=(16,), batch=32), progress=False)
    assert [r["iteration"] for r in recs] == [20, 40]
    last = recs[-1]
    for k in ("critic_loss", "actor_loss", "alpha", "entropy", "return", "reward_speed", "reward_yaw", "reward_slip"):
        assert math.isfinite(last[k]), k
    assert last["reward_speed"] <= 0 and last["reward_slip"] <= 0

