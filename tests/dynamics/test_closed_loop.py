"""The closed-loop check from the brake onset: a controller braking inside the model on its own predictions."""

import numpy as np
import pytest
import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.dataset import read_manifest
from pipeline.dynamics.closed_loop import by_controller, closed_loop, loop_error, recorded, rule_by_surface
from pipeline.dynamics.data import EpisodeSet
from pipeline.dynamics.env import onset_index
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.sim.controllers import make_controller
from pipeline.stages.train_dynamics import check_table, closed_loop_table
from tests.replay import Replay

I_V, I_AX, I_FB = (OBS_CHANNELS.index(c) for c in ("v", "ax", "f_brake"))


@pytest.fixture
def model(norm, seeded):
    return DynamicsModel(ModelConfig(20, 16, (16,), 0.0), norm).eval()


def test_recorded_side_starts_at_the_pedal_and_ends_at_standstill(episodes):
    tr = episodes[0]
    start = onset_index(tr.obs, 20)
    for e in range(len(tr)):
        fb = tr.obs[e, :, I_FB].numpy()
        assert start[e] == np.flatnonzero(fb > 30.0)[0]
    rec = recorded(tr, start)
    v = tr.obs[0, start[0]:tr.length[0], I_V].numpy()
    n = np.flatnonzero(v < 1.0)[0]
    assert rec["stop_s"][0] == pytest.approx(n * 0.02)
    assert rec["ax"][0] == pytest.approx(tr.obs[0, start[0] + 1:start[0] + 1 + n, I_AX].mean().item())
    assert (rec["ax"] < -2.0).all() and (rec["stop_s"] > 0.5).all()  # 40 km/h stops


def test_the_controller_drives_the_model_and_long_stops_are_cut_at_h_max(episodes, model):
    tr = episodes[0]
    full = closed_loop(model, tr, 20, make_controller("no_control"), h_max=30)
    dump = closed_loop(model, tr, 20, _Decrease(), h_max=30)
    assert full["ax"].shape == (8 * len(tr),) and np.isfinite(full["ax"]).all()
    assert np.array_equal(full["ax"].reshape(8, -1), np.tile(full["ax"][:len(tr)], (8, 1)))  # no latent: repeats
    assert ((full["stop_s"] > 0) & (full["stop_s"] <= 30 * 0.02 + 1e-9)).all()
    assert not np.allclose(full["ax"], dump["ax"])  # the codes reach the model: it is closed loop
    again = closed_loop(model, tr, 20, make_controller("no_control"), h_max=30)
    assert np.array_equal(full["ax"], again["ax"])


def test_a_latent_model_draws_each_episode_anew(episodes, norm, seeded):
    tr = episodes[0]
    latent = DynamicsModel(ModelConfig(20, 16, (16,), 0.0, latent=2), norm).eval()
    out = closed_loop(latent, tr, 20, make_controller("no_control"), h_max=30, draws=4)["ax"].reshape(4, -1)
    assert out.shape == (4, len(tr)) and (out.std(0) > 0).all()


def test_the_check_reports_a_latent_models_spread_of_worlds_from_one_onset(dataset, episodes, norm, seeded):
    val = episodes[1]  # one run, recorded with rule on split friction
    latent = DynamicsModel(ModelConfig(20, 16, (16,), 0.0, latent=2), norm).eval()
    res = rule_by_surface(latent, val, read_manifest(dataset), 20, h_max=30)
    assert res["split.ax_model_p10"] < res["split.ax_model_p90"]  # the draws are different worlds
    assert res["split.ax_model_p10"] <= res["split.ax_model"] <= res["split.ax_model_p90"]


class _Decrease:
    """Code 2 on every wheel (a real controller of the interface, written out here)."""

    def reset(self, seeds):
        self.n = len(seeds)

    def act(self, obs):
        return np.full((obs.shape[0], 4), 2, dtype=np.int64)


def test_rule_by_surface_checks_the_rule_runs_per_surface(dataset, episodes, model):
    man = read_manifest(dataset)
    tr, val = episodes  # train: low random, high random, high rule; validation: split rule
    high = rule_by_surface(model, tr, man, 20, h_max=30)
    split = rule_by_surface(model, val, man, 20, h_max=30)
    assert set(high) == {f"high.{k}_{s}" for k in ("ax", "stop_s") for s in ("model", "recorded")} | {
        "high.ax_model_p10", "high.ax_model_p90"}
    assert {k.split(".")[0] for k in split} == {"split"}
    # one split-friction run, a model without a latent: its 8 draws are one world, no spread
    assert split["split.ax_model_p10"] == pytest.approx(split["split.ax_model_p90"])
    assert split["split.ax_model_p10"] == pytest.approx(split["split.ax_model"])
    assert high["high.ax_recorded"] < split["split.ax_recorded"] < 0  # asphalt brakes harder than split friction
    assert high["high.stop_s_model"] <= 30 * 0.02 + 1e-9
    randoms = EpisodeSet(tr.ids[:2], tr.obs[:2], tr.u[:2], tr.length[:2])
    assert rule_by_surface(model, randoms, man, 20) == {}
    table = closed_loop_table({"ours": {f"closed_loop.{k}": v for k, v in (high | split).items()},
                               "theirs": {f"closed_loop.{k}": v for k, v in high.items()}})
    assert "| high | ours |" in table and "| split | ours |" in table and "| high | theirs |" in table
    assert "| split | theirs |" not in table
    assert f"{high['high.ax_model_p10']:.3g} … {high['high.ax_model_p90']:.3g}" in table
    assert closed_loop_table({}) == "" and closed_loop_table({"ours": {}}) == ""


class Coast(Replay):
    """A "model" in which the car keeps its speed whatever the valves do: it never stops."""

    def predict(self, state, obs, u, driver_next, sample=False, generator=None):
        return obs, obs, torch.zeros_like(obs)


def _all(episodes) -> EpisodeSet:
    """Both splits in one set, padded to the longer one's length."""
    tr, va = episodes
    t = max(tr.obs.shape[1], va.obs.shape[1])

    def pad(x):
        return torch.cat([x, x[:, -1:].expand(-1, t - x.shape[1], -1)], 1)

    return EpisodeSet(tr.ids + va.ids, torch.cat([pad(tr.obs), pad(va.obs)]), torch.cat([pad(tr.u), pad(va.u)]),
                      torch.cat([tr.length, va.length]))


def test_the_check_against_the_recordings_is_exact_for_a_model_that_replays_them(dataset, episodes):
    eps = _all(episodes)
    man = read_manifest(dataset)
    res = by_controller(Replay(eps.obs, 20), eps, man, 20, h_max=400)
    # the rule runs (high, split) are checked, the random ones cannot be braked again
    assert set(res) == {f"rule.{s}.{k}" for s in ("high", "split")
                        for k in ("distance_ratio", "lock_model", "lock_recorded", "lock_disagreement",
                                  "known_surface")}
    for s in ("high", "split"):
        assert res[f"rule.{s}.distance_ratio"] == pytest.approx(1.0, abs=1e-6)
        assert res[f"rule.{s}.lock_model"] == res[f"rule.{s}.lock_recorded"]
        assert res[f"rule.{s}.lock_disagreement"] == 0.0 and res[f"rule.{s}.known_surface"] == 1.0
    assert loop_error(res) == pytest.approx(0.0, abs=1e-6)
    coast = by_controller(Coast(eps.obs, 20), eps, man, 20, h_max=100)  # never stops: cut at 2 s of 40 km/h
    assert all(coast[f"rule.{s}.distance_ratio"] > 1.5 for s in ("high", "split"))
    assert loop_error(coast) > 0.5
    assert all(coast[f"rule.{s}.lock_model"] == 0.0 for s in ("high", "split"))  # a coasting car locks nothing
    assert coast["rule.high.lock_disagreement"] == coast["rule.high.lock_recorded"]
    table = check_table({"m": {f"closed_loop_check.{k}": v for k, v in res.items()} | {"closed_loop_check.error": 0.0}})
    assert "| rule | high | m | 1.000 |" in table and "m 0.000" in table


def test_the_closed_loop_error_weighs_a_wrong_lock_up_verdict_as_a_distance_10_percent_off():
    def cell(name, ratio, wrong, known=1.0):
        return {f"{name}.distance_ratio": ratio, f"{name}.lock_disagreement": wrong, f"{name}.known_surface": known}

    assert loop_error(cell("rule.high", 0.9, 0.0)) == pytest.approx(0.1)
    assert loop_error(cell("rule.high", 0.9, 1.0)) == pytest.approx(0.2)
    two = cell("rule.high", 0.9, 1.0) | cell("abs.low", 1.3, 0.5)
    assert loop_error(two) == pytest.approx((0.1 + 0.3) / 2 + 0.1 * (1.0 + 0.5) / 2)
    assert loop_error(two | cell("abs.split", 3.0, 1.0, known=0.0)) == pytest.approx(loop_error(two))  # no world
    assert loop_error(cell("abs.split", 3.0, 1.0, known=0.0)) == float("inf")
    assert loop_error({}) == float("inf") and loop_error(cell("rule.high", float("nan"), 0.0)) == float("inf")
