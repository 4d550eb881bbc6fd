"""The Algorithm-1 loop in a learned model, the best-policy bookkeeping, the simulator and model checks."""

import math

import numpy as np
import pytest
import torch

from pipeline.dynamics.env import ModelEnv, controller_act
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.train import TrainParams, train
from pipeline.policy.act import Policy
from pipeline.policy.buffer import ReplayBuffer
from pipeline.policy.check import SimCheck, bar_score, target
from pipeline.policy.features import state_dim
from pipeline.policy.model_check import model_returns
from pipeline.policy.nets import Actor
from pipeline.policy.reward import reward_terms
from pipeline.policy.sac import SACParams
from pipeline.policy.train import CURVE_UPDATES, PolicyTrainParams, curve_every, train_policy
from pipeline.sim.controllers import make_controller
from pipeline.stages.train_policy import BestTracker, checks_table


@pytest.fixture(scope="module")
def model(episodes, norm):
    torch.manual_seed(0)
    m, _ = train(DynamicsModel(ModelConfig(20, 16, (16,), 0.0), norm), episodes[0],
                 TrainParams(epochs=2, m=2, batch=32), progress=False)
    return m


@pytest.mark.parametrize("design", [{}, {"decisions": "slip", "aug_mode": "scale", "input_scales": "floored",
                                         "heading_weight": 5.0, "slip_band": (0.05, 0.3)}])
def test_loop_logs_each_window_with_consistent_returns_and_checks(model, episodes, design):
    env = ModelEnv(model, episodes[0], 20, 8, h_max=15, braking_starts=True)  # every window sees episodes end
    seen = []

    def evaluate(policy):
        seen.append(policy.act(np.zeros((2, 20, 18), np.float32)))
        return {"sim.score": float(len(seen))}

    norm = {"obs_mean": model.obs_mean, "obs_std": model.obs_std}
    _, recs = train_policy(env, norm, 15.5, 2.68, PolicyTrainParams(envs=8, iterations=60, warmup_iterations=10,
                                                                    h_max=15, eval_every=20, buffer=1024, **design),
                           SACParams(hidden=(16,), batch=16), evaluate, progress=False)
    assert [r["iteration"] for r in recs] == [20, 40, 60]
    assert [r["sim.score"] for r in recs] == [1.0, 2.0, 3.0]
    assert all(c.shape == (2, 4) and ((c >= 0) & (c <= 3)).all() for c in seen)
    for r in recs:
        assert {"critic_loss", "actor_loss", "alpha", "entropy", "return", "length"} <= set(r)
        # the training reward is its terms; the paper's is logged beside it: the same terms with the contract's
        # slip band [0.1, 0.2], which counts every wheel outside [0.05, 0.3] as outside too, and no heading term
        terms = r["reward_speed"] + r["reward_yaw"] + r["reward_slip"]
        assert r["return"] == pytest.approx(terms + r["reward_heading"], abs=1e-3)
        if design:
            assert r["reward_paper"] <= terms + 1e-3
        else:
            assert r["reward_paper"] == pytest.approx(terms, abs=1e-3)
        assert 1 <= r["length"] <= 15 and r["reward_speed"] < 0 and r["reward_slip"] <= 0
        assert (r["reward_heading"] < 0) == bool(design)


def test_training_curves_come_between_the_checks_and_leave_the_check_records_alone(model, episodes):
    """``curve``: a point every ``curve_every`` iterations and at every check window's end, each averaging only the
    updates and episodes since the point before; the check records (``learning_curves.csv``) are the same with or
    without it."""
    p = PolicyTrainParams(envs=8, iterations=60, warmup_iterations=10, h_max=30, eval_every=30, buffer=1024)
    norm = {"obs_mean": model.obs_mean, "obs_std": model.obs_std}
    points = []

    def run(curve=None):
        env = ModelEnv(model, episodes[0], 20, 8, h_max=30, braking_starts=True, seed=0)
        return train_policy(env, norm, 15.5, 2.68, p, SACParams(hidden=(16,), batch=16), progress=False,
                            curve=curve)[1]

    plain, with_curve = run(), run(lambda it, point: points.append((it, point)))
    assert plain == with_curve and [r["iteration"] for r in plain] == [30, 60]
    assert curve_every(p) == 6 and [it for it, _ in points] == [12, 18, 24, 30, 36, 42, 48, 54, 60]  # 6: warm-up
    assert all({"critic_loss", "actor_loss", "alpha", "entropy", "q"} <= set(pt) for _, pt in points)
    assert not any(k.startswith(("sim.", "model.")) for _, pt in points for k in pt)
    # a check window's SAC means are the curve points' means, weighted by their updates (6 each, 2 in the first)
    first = [pt["critic_loss"] for it, pt in points if it <= 30]
    assert plain[0]["critic_loss"] == pytest.approx((2 * first[0] + 6 * sum(first[1:])) / 20)
    # paper scale: a point every CURVE_UPDATES updates; short check windows get 5 points at least
    assert curve_every(PolicyTrainParams(iterations=100_000, eval_every=2000)) == CURVE_UPDATES
    assert curve_every(PolicyTrainParams(eval_every=2000, updates_per_iteration=4)) == CURVE_UPDATES // 4
    assert curve_every(PolicyTrainParams(eval_every=3)) == 1


def test_a_held_choice_stays_for_its_steps_and_is_one_transition(model, episodes, monkeypatch):
    """``decision_steps``: the roll-outs keep each sampled choice for that many control steps (with valve decisions
    the codes on the bus are the choices, so they change only at a decision), and each hold is stored once, as one
    transition over its steps (discount gamma^k; fewer steps only where the episode ended inside the hold), not
    once per 20 ms step."""
    env = ModelEnv(model, episodes[0], 20, 8, h_max=27, braking_starts=True)  # 27: truncations inside a hold
    applied, step = [], env.step

    def spy(u):
        applied.append((env.steps.clone(), u.clone()))
        return step(u)

    monkeypatch.setattr(env, "step", spy)
    stored = []
    discounts = []
    add = ReplayBuffer.add

    def spy_add(self, s, a, r, s2, terminal, discount):
        stored.append(len(s))
        discounts.append(discount)
        add(self, s, a, r, s2, terminal, discount)

    monkeypatch.setattr(ReplayBuffer, "add", spy_add)
    k, gamma = 5, 0.9
    train_policy(env, {"obs_mean": model.obs_mean, "obs_std": model.obs_std}, 15.5, 2.68,
                 PolicyTrainParams(envs=8, iterations=60, warmup_iterations=10, h_max=27, eval_every=60, buffer=1024,
                                   decision_steps=k), SACParams(hidden=(16,), batch=16, gamma=gamma), progress=False)
    pairs = list(zip(applied[:-1], applied[1:], strict=True))
    for (steps, u), (steps_next, u_next) in pairs:
        inside = (steps_next % k != 0) & (steps_next == steps + 1)  # the same episode, inside a hold
        assert torch.equal(u_next[inside], u[inside])
    assert any((u_next != u).any() for (_, u), (_, u_next) in pairs)  # and it does choose
    holds = sum(int((steps % k == 0).sum()) for steps, _ in applied)
    assert holds - 8 <= sum(stored) <= holds < 8 * 60 / 2  # one per hold; the 8 last ones may still be open
    d = torch.cat(discounts)
    powers = torch.tensor([gamma ** j for j in range(1, k + 1)])
    assert torch.isclose(d[:, None], powers[None, :]).any(1).all()  # gamma^j, j <= k steps summed
    assert torch.isclose(d, torch.tensor(gamma ** k)).float().mean() > 0.5  # most holds ran their k steps


def test_best_tracker_keeps_frozen_copies_by_each_criterion():
    torch.manual_seed(0)
    actor = Actor(state_dim(2), (8,))
    pol = Policy(actor, torch.zeros(18), torch.ones(18), 2)
    tracker = BestTracker()
    x = torch.randn(5, 2, 18)
    tracker.update(10, {"model.total": -50.0, "sim.score": 3.0, "sim.bar": 1.2}, pol)
    first = pol.act(x)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(torch.randn_like(p))
    tracker.update(20, {"model.total": -40.0, "sim.score": 5.0, "sim.bar": 1.01}, pol)  # better return and bar
    assert tracker.summary("sim")["iteration"] == 10 and tracker.summary("model")["iteration"] == 20
    assert tracker.summary("bar")["iteration"] == 20 and tracker.score("bar") == 1.01  # the bar ranks by abs
    assert np.array_equal(tracker.policy("sim").act(x), first)  # a copy, not the training actor
    assert tracker.score("sim") == 3.0 and tracker.score("model") == 40.0
    assert math.isinf(BestTracker().score("sim"))
    with pytest.raises(RuntimeError, match="ever checked"):
        BestTracker().policy("sim")


def test_sim_check_scores_abs_above_the_locking_controllers():
    check = SimCheck(seeds=(1,))
    abs_, rule, none = (check.baseline(n) for n in ("abs", "rule", "no_control"))
    assert abs_["sim.lockup_share"] == 0 and none["sim.lockup_share"] == 1
    assert abs_["sim.score"] < rule["sim.score"] < none["sim.score"]
    # no control locks every wheel: on high friction it stops later than the slip rule
    assert none["sim.distance_high"] > rule["sim.distance_high"]
    # the contract's reward on the car: locked wheels sit outside the slip band for the whole stop
    assert none["sim.return"] < rule["sim.return"] < 0
    high = SimCheck(seeds=(1,), scenarios=("high_adhesion_straight",))
    assert high.baseline("no_control")["sim.return"] < high.baseline("abs")["sim.return"]


def test_the_training_reward_counts_the_slip_band_it_is_given_and_the_contract_keeps_its_own():
    """A wheel at slip 0.07 is outside the contract's band (0.1-0.2) and inside the default profile's (0.05-0.3): the
    slip term charges it under one and not the other; the other terms do not depend on the band."""
    obs = torch.zeros(1, 18)
    obs[0, 0] = 40.0  # v (km/h)
    obs[0, 1:5] = torch.tensor([40.0 * (1 - 0.07), 40.0 * (1 - 0.15), 40.0 * (1 - 0.15), 40.0 * (1 - 0.15)])
    contract, wide = reward_terms(obs, 15.5, 2.68), reward_terms(obs, 15.5, 2.68, band=(0.05, 0.3))
    assert contract["slip"].item() == pytest.approx(-0.2) and wide["slip"].item() == 0.0
    assert contract["speed"].item() == wide["speed"].item() and contract["yaw"].item() == wide["yaw"].item()


def test_the_bar_score_never_trades_a_broken_bar_for_distance():
    """The window selection's number (``check.bar_score``): the worst distance ratio to abs; a lock-up or a
    deviation beyond 1.5 deg in any checked run costs more than any distance gain, so a window that meets the bar
    on the check is always chosen over one that breaks it by 0.01 deg or one lock-up."""
    ref = {"sim.distance_high": 7.0, "sim.distance_low": 16.0}

    def rec(high, low, dev=1.0, lock=0.0):
        return {"sim.distance_high": high, "sim.distance_low": low, "sim.deviation_max": dev,
                "sim.lockup_share": lock}

    meets = bar_score(rec(7.35, 16.8), ref)  # 5 % long on both: within the bar
    assert meets == pytest.approx(1.05)
    assert bar_score(rec(6.3, 14.4, dev=1.51), ref) > meets  # 10 % shorter, 0.01 deg over the bar
    assert bar_score(rec(6.3, 14.4, lock=1 / 15), ref) > meets  # one locked run of 15
    assert bar_score(rec(6.3, 14.4, dev=3.0), ref) > bar_score(rec(6.3, 14.4, dev=2.0), ref)  # worse: ranked


def test_target_says_per_surface_whether_the_policy_stops_shorter_than_every_baseline():
    def car(high, low):
        return {"sim.distance_high": high, "sim.distance_low": low, "sim.deviation_max": 1.0}

    scores = {"rule": car(6.6, 19.2), "no_control": car(8.4, 18.8), "policy": car(6.5, 18.9)}
    t = target(scores)
    assert t["target.high"] == 1.0 and t["target.low"] == 0.0 and t["target.met"] == 0.0
    assert t["target.margin_high"] == pytest.approx(0.1) and t["target.margin_low"] == pytest.approx(-0.1)
    scores["policy"] = car(6.5, 18.7)
    assert target(scores)["target.met"] == 1.0
    assert checks_table({**scores, "policy": scores["policy"] | target(scores)}).rstrip().endswith(
        "high yes (+0.10 m), low yes (+0.10 m).")


def test_controller_act_resets_its_controller_for_every_new_roll_out():
    """Two roll-outs of the same size with one controller: the second starts from a reset, not from the first's
    state (a rule or abs remembers its phase); a change of the row count resets as well."""
    from pipeline.sim.controllers import Controller

    class Stepping(Controller):
        def act(self, obs):
            self.n += 1
            return np.full((len(obs), 4), self.n, dtype=np.int64)

    c, w = Stepping(), torch.zeros(3, 20, 18)
    first = controller_act(c)
    assert [int(first(w)[0, 0]) for _ in range(3)] == [1, 2, 3]
    second = controller_act(c)  # the same controller, the same three rows
    assert int(second(w)[0, 0]) == 1 and int(second(torch.zeros(5, 20, 18))[0, 0]) == 1


def test_model_returns_follow_the_reward_and_the_controller(model, episodes):
    env = ModelEnv(model, episodes[0], 20, 16, h_max=60, braking_starts=True)
    a = model_returns(env, controller_act(make_controller("no_control")), 15.5, 2.68, seed=4)
    b = model_returns(env, controller_act(make_controller("no_control")), 15.5, 2.68, seed=4)
    assert a == b  # same seed, same starts, same episodes
    assert a["model.total"] == pytest.approx(a["model.speed"] + a["model.yaw"] + a["model.slip"], abs=1e-3)
    dump = model_returns(env, lambda w: torch.full((w.shape[0], 4), 2), 15.5, 2.68, seed=4)
    assert dump != a and 1 <= dump["model.length"] <= 60
    table = checks_table({"rule": {**a, "sim.score": 1.0}})
    assert table.splitlines()[2].startswith("| rule | nan | nan | nan | nan | nan | 1 | nan | ")


def test_policy_params_are_validated_and_profiles_apply():
    from pipeline.config import load_params, policy_config
    from pipeline.profiles import apply_profile
    from tests.conftest import ROOT

    base = load_params(ROOT / "params.yaml")
    cfg = policy_config(base)
    assert cfg.sac.hidden == (256, 256) and cfg.sac.batch == 256 and cfg.output == "bar" and cfg.seeds
    paper = policy_config(apply_profile(base, "paper", ROOT))
    assert paper.output == "sim"  # the paper's selection: the check score, not our ABS bar
    assert (paper.sac.gamma, paper.sac.tau, len(paper.seeds)) == (0.99, 0.005, 5)
    # the default profile's policy design departs from the paper's (bench/RESULTS.md); the paper profile keeps it
    t, pt = cfg.train, paper.train
    assert (t.decisions, t.aug_mode, t.input_scales, t.heading_weight > 0, t.heading_input, t.slip_band) == \
        ("slip_yaw", "scale", "floored", True, True, (0.05, 0.3))
    assert (pt.decisions, pt.aug_mode, pt.input_scales, pt.heading_weight, pt.recorded_share, pt.heading_input,
            pt.slip_band, pt.decision_steps, paper.sac.init_alpha) == \
        ("valve", "shift", "data", 0.0, 0.0, False, (0.1, 0.2), 1, 0.02)
    assert (t.decision_steps, cfg.sac.gamma) == (10, 0.99) and SimCheck.of(cfg).slip_band == (0.05, 0.3)
    for bad, msg in (({"flux": 1}, "flux"), ({"decisions": "pedal"}, "policy.decisions = 'pedal': must be one of"),
                     ({"aug_mode": "add"}, "aug_mode"), ({"input_scales": "raw"}, "input_scales"),
                     ({"recorded_share": 0.5}, "needs decisions: valve"), ({"output": "best"}, "output"),
                     ({"net": "wheel"}, "heading_input = true: needs net: joint"),
                     ({"seeds": []}, "seed"),
                     ({"aug_low_kmh": 10, "aug_high_kmh": 0}, "aug_low_kmh"),
                     ({"n_step": 0}, "n_step = 0: must be an integer >= 1"),
                     ({"recorded_share": 1.0}, "recorded_share"),
                     ({"net": "graph"}, "net = 'graph': must be one of joint, wheel"),
                     ({"slip_band": [0.3, 0.05]}, r"slip_band = \[0.3, 0.05\]: must be a list \[low, high\]"),
                     ({"slip_band": [0.1]}, r"slip_band = \[0.1\]: must be a list \[low, high\]"),
                     ({"warmup_iterations": 5}, "warmup_iterations = 5: must be >= n_step x decision_steps")):
        with pytest.raises(ValueError, match=msg):
            policy_config({"policy": {**base["policy"], **bad}})


def test_train_policy_cli_explains_itself(capsys):
    from pipeline.cli import main

    with pytest.raises(SystemExit):
        main(["train-policy", "--help"])
    out = capsys.readouterr().out
    assert "reinvbc-policy" in out and "--dynamics" in out
