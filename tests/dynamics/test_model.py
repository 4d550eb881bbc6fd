import dataclasses
import math

import pytest
import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.dynamics import checkpoint
from pipeline.dynamics.baselines import MLPEnsemble, train_ensemble
from pipeline.dynamics.data import sample_windows
from pipeline.dynamics.env import ModelEnv
from pipeline.dynamics.model import DynamicsModel, ModelConfig, gaussian_nll
from pipeline.dynamics.train import TrainParams, horizon, rollout_loss, train
from pipeline.dynamics.validate import metrics, rollout

I = {c: i for i, c in enumerate(OBS_CHANNELS)}  # noqa: E741
SMALL = ModelConfig(h=8, hidden=16, fc=(16, 16), dropout=0.0)


def _batch(episodes, h=8, m=5, n=6, seed=1):
    return sample_windows(episodes[0], n, h, m, torch.Generator().manual_seed(seed))


def test_shapes(episodes, norm, seeded):
    model = DynamicsModel(SMALL, norm).eval()
    obs, u, valid = _batch(episodes)
    st = model.warm_up(obs[:, :8])
    nxt, mean, log_std = model.predict(st, obs[:, 7], u[:, 7], obs[:, 8])
    assert nxt.shape == (6, 18) and mean.shape == (6, 15) and log_std.shape == (6, 15)
    assert valid.shape == (6, 5) and valid.dtype == torch.bool
    for c in ("f_brake", "f_acc", "steer"):  # driver inputs at t+1 come from the data
        assert torch.equal(nxt[:, I[c]], obs[:, 8, I[c]])


@pytest.mark.parametrize("channel,module,parent", [("yaw_rate", "pressure", False), ("p_fl", "pressure", True),
                                                   ("steer", "wheel", False), ("v", "wheel", True),
                                                   ("f_brake", "speed", False)])
def test_a_module_sees_only_its_parents_history(episodes, norm, seeded, channel, module, parent):
    model = DynamicsModel(SMALL, norm).eval()
    obs, u, _ = _batch(episodes)
    pert = obs.clone()
    pert[:, :8, I[channel]] += 5.0
    cond = _cond(model, module, obs[:, 8], u[:, 7])
    with torch.no_grad():
        a = model.nets[module].head(model.warm_up(obs[:, :8])[module], cond)
        b = model.nets[module].head(model.warm_up(pert[:, :8])[module], cond)
    assert torch.allclose(a[0], b[0]) != parent


def _cond(model, module, nxt, u):
    node = model.nets[module].node
    cond = model.norm_obs(nxt)[:, [I[c] for c in node.next_inputs]]
    if node.action:
        cond = torch.cat([cond, torch.nn.functional.one_hot(u.long(), 4).flatten(1).float()], dim=-1)
    return cond


def test_the_action_reaches_the_pressures_and_nothing_else_directly(episodes, norm, seeded):
    model = DynamicsModel(SMALL, norm).eval()
    obs, u, _ = _batch(episodes)
    with torch.no_grad():
        st = model.warm_up(obs[:, :8])
        _, m1, _ = model.predict(st, obs[:, 7], torch.full_like(u[:, 7], 0), obs[:, 8])
        _, m2, _ = model.predict(st, obs[:, 7], torch.full_like(u[:, 7], 2), obs[:, 8])
    assert not torch.allclose(m1[:, :4], m2[:, :4])  # pressures react to the valves
    # downstream modules only see the valves through the predicted pressures: with the pressure head fixed,
    # they would not move — check the wheel head has no action input at all
    assert model.nets["wheel"].body[0].in_features == SMALL.hidden + 4


def test_rollout_loss_at_m1_is_the_one_step_loss(episodes, norm, seeded):
    model = DynamicsModel(SMALL, norm).eval()
    obs, u, valid = _batch(episodes, m=1)
    with torch.no_grad():
        st = model.warm_up(obs[:, :8])
        _, mean, log_std = model.predict(st, obs[:, 7], u[:, 7], obs[:, 8])
        one = gaussian_nll(mean, log_std, model.target(obs[:, 7], obs[:, 8])).mean(-1)
        one = (one * valid[:, 0]).sum() / valid[:, 0].sum()
        assert float(rollout_loss(model, obs, u, valid)) == pytest.approx(float(one), rel=1e-6)


def test_curriculum_grows_to_m():
    p = TrainParams(epochs=10, m=20, curriculum=0.5)
    hs = [horizon(e, p) for e in range(10)]
    assert hs[0] == 1 and hs == sorted(hs) and hs[-1] == 20 and hs[5] == 20


def test_model_overfits_a_tiny_dataset(episodes, norm, seeded):
    model = DynamicsModel(SMALL, norm)
    gen = torch.Generator().manual_seed(0)
    obs, u, valid = sample_windows(episodes[0], 32, 8, 3, gen)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = rollout_loss(model, obs, u, valid).item()
    for _ in range(250):
        loss = rollout_loss(model, obs, u, valid)
        opt.zero_grad()
        loss.backward()
        opt.step()
    # NLL is unbounded below; from ~+1 per variable it must fall by at least 3 nats
    assert float(loss.detach()) < first - 3.0


def test_training_keeps_the_best_validated_model_and_improves_rollouts(episodes, norm, seeded):
    tr, val = episodes
    model = DynamicsModel(SMALL, norm)
    before = metrics(rollout(model.eval(), val, 8), val, 8, norm["obs_std"])["normalised_rmse@full"]
    scores = []

    def score(m):
        s = metrics(rollout(m, val, 8), val, 8, norm["obs_std"])["normalised_rmse@full"]
        scores.append(s)
        return s

    model, hist = train(model, tr, TrainParams(epochs=6, m=4, lr=3e-3, eval_every=1), score, progress=False)
    after = metrics(rollout(model, val, 8), val, 8, norm["obs_std"])["normalised_rmse@full"]
    assert after == pytest.approx(min(scores)) and after < before
    assert [r["horizon"] for r in hist][-1] == 4


@pytest.mark.parametrize("latent", [0, 3])
def test_save_load_round_trip_and_mismatch(episodes, norm, tmp_path, seeded, latent):
    model = DynamicsModel(dataclasses.replace(SMALL, latent=latent), norm).eval()
    checkpoint.save(model, tmp_path / "m")
    back = checkpoint.load(tmp_path / "m")
    obs, u, _ = _batch(episodes)
    with torch.no_grad():
        a = model.predict(model.warm_up(obs[:, :8]), obs[:, 7], u[:, 7], obs[:, 8])[0]
        b = back.predict(back.warm_up(obs[:, :8]), obs[:, 7], u[:, 7], obs[:, 8])[0]
    assert torch.equal(a, b) and back.cfg.latent == latent
    checkpoint.save(back, tmp_path / "again")  # the same weights, the same bytes
    assert (tmp_path / "m" / "model.pt").read_bytes() == (tmp_path / "again" / "model.pt").read_bytes()
    import json

    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    cfg["model"]["hidden"] = 32
    (tmp_path / "m" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="do not fit the saved config"):
        checkpoint.load(tmp_path / "m")
    with pytest.raises(FileNotFoundError):
        checkpoint.load(tmp_path / "nothing")


def test_batched_model_env_equals_a_step_by_step_loop(episodes, norm, seeded):
    model = DynamicsModel(SMALL, norm).eval()
    env = ModelEnv(model, episodes[0], 8, batch=4, seed=3)
    env.reset()
    ep, t0 = env.ep.clone(), env.t.clone()
    actions = torch.randint(0, 4, (12, 4, 4), generator=torch.Generator().manual_seed(5))
    batched = [env.step(a)[0].clone() for a in actions]
    for i in range(4):
        single = ModelEnv(model, episodes[0], 8, batch=1)
        single.reset_at(ep[i: i + 1], t0[i: i + 1])
        for k, a in enumerate(actions):
            w, _, _ = single.step(a[i: i + 1])
            assert torch.allclose(w[0], batched[k][i], atol=1e-5), (i, k)


def test_model_env_terminates_at_standstill_and_truncates(episodes, norm, seeded):
    model = DynamicsModel(SMALL, norm).eval()
    env = ModelEnv(model, episodes[0], 8, batch=16, h_max=5, seed=1)
    env.reset()
    for _ in range(5):
        _, term, trunc = env.step(torch.full((16, 4), 3))
    assert (term | trunc).all() and trunc.any()
    before = env.window.clone()
    assert env.reset(torch.tensor([0, 1])).shape == (16, 8, 18)  # rows 0 and 1 restart, the others stay
    assert torch.equal(env.window[2:], before[2:]) and int(env.steps[0]) == 0 and int(env.steps[2]) == 5


def test_mlp_ensemble_trains_and_rolls_out(episodes, norm, seeded):
    tr, val = episodes
    ens = MLPEnsemble(8, norm, members=3, hidden=(32, 32))
    before = metrics(rollout(ens.eval(), val, 8), val, 8, norm["obs_std"])["normalised_rmse@full"]
    train_ensemble(ens, tr, epochs=15, batch=32, lr=3e-3, seed=0)
    after = metrics(rollout(ens, val, 8), val, 8, norm["obs_std"])["normalised_rmse@full"]
    assert math.isfinite(after) and after < before
    st = ens.warm_up(val.obs[:, :8])
    nxt, _, _ = ens.predict(st, val.obs[:, 7], val.u[:, 7], val.obs[:, 8], sample=True,
                            generator=torch.Generator().manual_seed(0))
    assert nxt.shape == (len(val), 18)


def test_model_env_can_start_only_while_braking(episodes, norm, seeded):
    model = DynamicsModel(SMALL, norm).eval()
    env = ModelEnv(model, episodes[0], 8, batch=64, seed=2, braking_starts=True)
    window = env.reset()
    assert (window[:, -1, I["f_brake"]] > 30.0).all()
    anywhere = ModelEnv(model, episodes[0], 8, batch=64, seed=2).reset()
    assert (anywhere[:, -1, I["f_brake"]] <= 30.0).any()  # the default also starts in the cruising pre-roll


def _two_worlds(n: int = 8, h: int = 8, m: int = 8):
    """Episodes whose windows are identical and whose futures are not: the car brakes at 0.5 km/h per step in
    half of them and at 2 km/h per step in the other half (as the same pre-braking window may precede a stop on
    asphalt or on ice). Returns the episode set, its normalisation and the two worlds' speeds after ``m``."""
    from pipeline.contract import WHEEL_SPEED_CHANNELS
    from pipeline.dynamics.data import EpisodeSet, Normaliser

    t = torch.arange(h + m, dtype=torch.float32)
    obs = torch.zeros(2 * n, h + m, len(OBS_CHANNELS))
    for e in range(2 * n):
        rate = 0.5 if e < n else 2.0
        v = 40.0 - rate * (t - (h - 1)).clamp_min(0)
        for c in ("v", *WHEEL_SPEED_CHANNELS):
            obs[e, :, I[c]] = v
    eps = EpisodeSet([f"e{e}" for e in range(2 * n)], obs, torch.full((2 * n, h + m, 4), 3),
                     torch.full((2 * n,), h + m))
    return eps, Normaliser.fit(eps).state(), (40.0 - 0.5 * m, 40.0 - 2.0 * m)


def _fit(model: DynamicsModel, eps, steps: int = 400) -> DynamicsModel:
    valid = torch.ones(len(eps), eps.obs.shape[1] - model.cfg.h, dtype=torch.bool)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(steps):
        loss = rollout_loss(model, eps.obs, eps.u, valid)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval()


def _final_speed(model: DynamicsModel, eps, draws: int, generator=None, z=None) -> torch.Tensor:
    h = model.cfg.h
    window = eps.obs[:1, :h].expand(draws, -1, -1)
    with torch.no_grad():
        state = model.warm_up(window, generator=generator)
        if z is not None:
            state["z"] = z
        cur = window[:, -1]
        for k in range(eps.obs.shape[1] - h):
            cur, _, _ = model.predict(state, cur, torch.full((draws, 4), 3), eps.obs[:1, h + k].expand(draws, -1))
            state = model.advance(state, cur)
    return cur[:, I["v"]]


def test_a_per_episode_latent_keeps_both_futures_of_one_window(seeded):
    eps, norm, (slow, fast) = _two_worlds()
    cfg = ModelConfig(h=8, hidden=16, fc=(32, 32), dropout=0.0, latent=2)
    latent = _fit(DynamicsModel(cfg, norm), eps)
    plain = _fit(DynamicsModel(ModelConfig(h=8, hidden=16, fc=(32, 32), dropout=0.0), norm), eps)
    # without a latent the model can only answer something between the two stops (36 and 24 km/h left)
    v_plain = float(_final_speed(plain, eps, 1)[0])
    assert fast + 3 < v_plain < slow - 3
    # prior draws of z: each a whole episode, together spanning both worlds
    v = _final_speed(latent, eps, 64, generator=torch.Generator().manual_seed(0))
    low, high = torch.quantile(v, torch.tensor([0.1, 0.9]))
    assert low < fast + 4 and high > slow - 3
    # the posterior tells the worlds apart from the recorded segments, and rolls out the right one
    with torch.no_grad():
        mu, _ = latent.encode(eps.obs, eps.u, torch.ones(eps.obs.shape[:2], dtype=torch.bool))
    n = len(eps) // 2
    assert float((mu[:n].mean(0) - mu[n:].mean(0)).norm()) > 1.0
    v_post = _final_speed(latent, eps, len(eps), z=mu)
    assert ((v_post[:n] - slow).abs() < 3).all() and ((v_post[n:] - fast).abs() < 3).all()


def test_the_latent_is_drawn_once_per_episode_and_redrawn_only_on_restart(episodes, norm, seeded):
    model = DynamicsModel(ModelConfig(h=8, hidden=16, fc=(16, 16), dropout=0.0, latent=3), norm).eval()
    env = ModelEnv(model, episodes[0], 8, batch=6, seed=4)
    env.reset()
    z = env.state["z"].clone()
    assert z.shape == (6, 3) and z.std() > 0.3  # prior draws, not the mean
    for _ in range(3):
        env.step(torch.full((6, 4), 3))
    assert torch.equal(env.state["z"], z)
    env.reset(torch.tensor([1]))
    assert not torch.equal(env.state["z"][1], z[1]) and torch.equal(env.state["z"][[0, 2, 3, 4, 5]], z[[0, 2, 3, 4, 5]])
    again = ModelEnv(model, episodes[0], 8, batch=6, seed=4)
    again.reset()
    assert torch.equal(again.state["z"], z)  # the env's seed fixes the draws
    mean, _ = model.prior_of(episodes[0].obs[:2, :8])
    assert torch.equal(model.warm_up(episodes[0].obs[:2, :8])["z"], mean)  # no generator: the prior's mean


def test_kl_of_diagonal_gaussians_matches_torch():
    from pipeline.dynamics.model import kl_normal

    mu_q, ls_q = torch.tensor([[0.3, -1.2], [0.5, 0.1]]), torch.tensor([[-0.5, 0.4], [0.2, -1.0]])
    mu_p, ls_p = torch.tensor([[0.0, 0.7], [0.5, 0.1]]), torch.tensor([[0.3, -0.2], [0.2, -1.0]])
    n = torch.distributions.Normal
    ref = torch.distributions.kl_divergence(n(mu_q, ls_q.exp()), n(mu_p, ls_p.exp())).sum(-1)
    assert torch.allclose(kl_normal(mu_q, ls_q, mu_p, ls_p), ref) and float(ref[1]) == 0.0


def test_dynamics_params_build_the_latent_and_refuse_bad_values():
    from pipeline.config import dynamics_config, load_params
    from tests.conftest import ROOT

    base = load_params(ROOT / "params.yaml")
    gru = {**base["dynamics"], "graph": "gru"}  # a latent is a GRU graph's (the physics graph draws worlds)
    cfg = dynamics_config({"dynamics": {**gru, "latent": 4, "kl_weight": 10.0}})
    assert cfg.latent == 4 and cfg.train.kl_weight == 10.0
    assert dynamics_config(base).latent == 0  # the default draws recorded worlds, no latent
    for bad, msg in (({"latent": -1}, "latent = -1: must be an integer >= 0"),
                     ({"kl_weight": -0.5}, "kl_weight = -0.5: must be a number >= 0")):
        with pytest.raises(ValueError, match=msg):
            dynamics_config({"dynamics": {**gru, **bad}})
