import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pipeline.contract import OBS_CHANNELS, reward_terms
from pipeline.sim.env import BrakingEnv, BrakingVectorEnv, default_sampler
from pipeline.sim.scenarios import make_episode


def test_env_passes_gymnasiums_checker_and_has_the_papers_spaces():
    env = BrakingEnv(h=20)
    with pytest.warns(UserWarning):  # unbounded Box: sensor values have no hard limits
        check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (20, len(OBS_CHANNELS))
    assert env.action_space.nvec.tolist() == [4, 4, 4, 4]


def test_episode_terminates_at_standstill_with_the_contract_reward():
    env = BrakingEnv(h=10)
    spec = make_episode("high_adhesion_straight", 40.0, seed=1)
    obs, _ = env.reset(seed=0, options={"episode": spec})
    assert np.allclose(obs, obs[0])  # the first window repeats the first sample
    total, n, term = 0.0, 0, False
    while not term:
        obs, r, term, trunc, info = env.step(np.full(4, 3))
        last = obs[-1]
        ref = reward_terms(last[[0]], last[[10]], last[[17]], last[None, 1:5], env.core.car.steering_ratio,
                           env.core.car.wheelbase_m)
        assert r == pytest.approx(float(ref["total"][0]), rel=1e-5)
        assert r == pytest.approx(info["reward_speed"] + info["reward_yaw"] + info["reward_slip"], rel=1e-5)
        total += r
        n += 1
        assert not trunc and n < 400
    assert obs[-1, 0] < 1.0 and n > 10


def test_vector_env_autoresets_on_the_next_step():
    venv = BrakingVectorEnv(4, h=5, sampler=default_sampler(speed_kmh=(15.0, 20.0)), max_steps=60)
    obs, _ = venv.reset(seed=3)
    assert obs.shape == (4, 5, 18)
    done_prev = np.zeros(4, dtype=bool)
    saw_reset = False
    for _ in range(150):
        obs, r, term, trunc, _ = venv.step(venv.action_space.sample())
        if done_prev.any():
            saw_reset = True
            # an env that ended last step starts over: reward 0, fresh window of one repeated sample
            assert np.all(r[done_prev] == 0.0) and not (term | trunc)[done_prev].any()
            assert np.allclose(obs[done_prev], obs[done_prev][:, :1])
        done_prev = term | trunc
    assert saw_reset


def test_vector_env_is_reproducible_from_its_seed():
    def roll(seed):
        venv = BrakingVectorEnv(3, h=4, max_steps=30)
        venv.reset(seed=seed)
        venv.action_space.seed(seed)
        return np.stack([venv.step(venv.action_space.sample())[0] for _ in range(40)])

    assert np.array_equal(roll(11), roll(11))
    assert not np.array_equal(roll(11), roll(12))
