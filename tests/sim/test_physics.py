"""Physics acceptance of the simulator: real assertions on simulated numbers."""

import numpy as np
import pytest

from pipeline.contract import G, slip_ratio
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import TEST_TRACK, make_episode
from pipeline.sim.simulator import TRUTH_CHANNELS, BrakingSim
from pipeline.sim.tyre import SURFACES

WHEEL_SPEEDS = ("w_fl", "w_fr", "w_rl", "w_rr")


def _run(name, speed, controller, seeds=(1,), **kw):
    return run_episodes([make_episode(name, speed, seed=s, **kw) for s in seeds], make_controller(controller))


def test_no_control_on_dry_at_100_locks_and_slides_to_the_locked_friction_distance():
    tr = _run("high_adhesion_straight", 100, "no_control")
    m = tr.metrics(0)
    assert m.lockup and all(t > 1.0 for t in m.lock_time_per_wheel_s)
    mu_locked = SURFACES[TEST_TRACK.high].mu_locked
    v = m.v0_kmh / 3.6
    assert m.distance_m == pytest.approx(v**2 / (2 * mu_locked * G), rel=0.10)


@pytest.mark.parametrize("controller", ["no_control", "rule", "random", "abs"])
@pytest.mark.parametrize("name,speed", [("high_adhesion_straight", 100), ("low_adhesion_straight", 55),
                                        ("split_friction_straight", 60), ("high_to_low_straight", 45),
                                        ("low_to_high_straight", 45), ("high_adhesion_curve", 30)])
def test_nothing_stops_shorter_than_the_friction_limit(controller, name, speed):
    tr = _run(name, speed, controller, seeds=(1, 2))
    for i, m in enumerate(tr.all_metrics()):
        assert m.stopped
        # v is measured along the vehicle's x axis; on split friction the uncontrolled car spins, so its
        # travelled distance comes from the true positions.
        x, y = tr.channel("x")[i], tr.channel("y")[i]
        on = np.flatnonzero(tr.channel("f_brake")[i] > 30)[0]
        travelled = np.hypot(np.diff(x[on:]), np.diff(y[on:])).sum()
        assert travelled >= 0.98 * tr.specs[i].ideal_distance_m()


@pytest.mark.parametrize("name,speed", [("high_adhesion_straight", 100), ("low_adhesion_straight", 55)])
def test_abs_prevents_lockup_near_the_friction_limit(name, speed):
    abs_ = _run(name, speed, "abs", seeds=(1, 2, 3))
    none = _run(name, speed, "no_control")
    for m in abs_.all_metrics():
        assert not m.lockup
        assert m.stopping_efficiency >= 0.85
        assert m.deviation_deg < 1.0
    if name.startswith("high"):
        assert max(m.distance_m for m in abs_.all_metrics()) < none.metrics(0).distance_m


def test_abs_never_locks_at_the_collection_speed_either():
    for name in ("high_adhesion_straight", "low_adhesion_straight", "split_friction_straight"):
        for m in _run(name, 40, "abs", seeds=(1, 2)).all_metrics():
            assert not m.lockup, name


def test_split_friction_spins_the_uncontrolled_car_and_abs_keeps_it_straight():
    none = _run("split_friction_straight", 40, "no_control").metrics(0)
    abs_ = _run("split_friction_straight", 40, "abs", seeds=(1, 2, 3)).all_metrics()
    assert none.deviation_deg > 10.0
    assert all(m.deviation_deg < 3.0 for m in abs_)


def _braking_slips(tr):
    v = tr.channel("v")
    w = np.stack([tr.channel(c) for c in WHEEL_SPEEDS], axis=-1)
    eta = slip_ratio(v, w)
    return eta[(tr.channel("f_brake") > 30) & (v > 10)]


def test_rule_keeps_slip_in_its_band_far_more_than_no_control():
    for name in ("high_adhesion_straight", "split_friction_straight", "low_adhesion_straight"):
        rule = _braking_slips(_run(name, 40, "rule", seeds=(1, 2)))
        none = _braking_slips(_run(name, 40, "no_control"))
        share_rule, share_none = np.mean(rule <= 0.2), np.mean(none <= 0.2)
        assert share_rule > share_none + 0.1, name
        if name != "low_adhesion_straight":  # at 50 Hz it overshoots into lock on low friction, like the paper's
            assert share_rule > 0.5, name


def test_rule_commands_follow_its_thresholds_exactly():
    rule = make_controller("rule")
    obs = np.zeros((5, 18))
    obs[:, 0] = 40.0
    eta = np.array([0.0, 0.05, 0.15, 0.5, 0.029])
    obs[:, 1:5] = (40.0 * (1 - eta))[:, None]
    rule.reset(np.arange(5))
    assert rule.act(obs)[:, 0].tolist() == [3, 1, 0, 2, 3]


def test_rule_anticipation_acts_on_the_slip_extrapolated_ahead():
    from pipeline.sim.controllers import RuleController

    def obs(eta):
        o = np.zeros((len(eta), 18))
        o[:, 0] = 40.0
        o[:, 1:5] = (40.0 * (1 - np.asarray(eta)))[:, None]
        return o

    paper, ahead = RuleController(), RuleController(anticipation=1.0)
    for c in (paper, ahead):
        c.reset(np.arange(3))
        first = c.act(obs([0.08, 0.25, 0.15]))[:, 0].tolist()
        assert first == [1, 2, 0]  # nothing to extrapolate from on the first step
    # rising 0.08 -> 0.15 reads 0.22 one step ahead (release early); falling 0.25 -> 0.19 reads 0.13 (hold);
    # steady 0.15 stays 0.15
    assert paper.act(obs([0.15, 0.19, 0.15]))[:, 0].tolist() == [0, 0, 0]
    assert ahead.act(obs([0.15, 0.19, 0.15]))[:, 0].tolist() == [2, 0, 0]
    with pytest.raises(ValueError, match="must rise"):
        RuleController(thresholds=(0.1, 0.1, 0.2))


def test_anticipating_the_slip_stops_the_rule_shorter_on_low_friction():
    # bench/rule_family.py: releasing a step early keeps low-friction wheels out of the locked branch
    from pipeline.sim.controllers import RuleController

    specs = [make_episode("low_adhesion_straight", 40, seed=s) for s in (1, 2)]
    paper = np.mean([m.distance_m for m in run_episodes(specs, RuleController()).all_metrics()])
    ahead = np.mean([m.distance_m for m in run_episodes(specs, RuleController(anticipation=1.0)).all_metrics()])
    assert ahead < paper - 0.5


def test_random_is_uniform_and_seeded():
    a = _run("high_adhesion_straight", 40, "random", seeds=(5, 6))
    b = _run("high_adhesion_straight", 40, "random", seeds=(5, 6))
    assert np.array_equal(a.commands, b.commands)
    assert not np.array_equal(a.commands[0], a.commands[1])
    counts = np.bincount(a.commands.ravel(), minlength=4) / a.commands.size
    assert np.all(np.abs(counts - 0.25) < 0.03)


def test_random_hold_keeps_each_draw_for_a_tenth_to_half_a_second_and_releases_the_brakes_for_long():
    a = _run("high_adhesion_straight", 40, "random_hold", seeds=(5, 6))
    b = _run("high_adhesion_straight", 40, "random_hold", seeds=(6,))
    assert np.array_equal(a.commands[1], b.commands[0])  # seeded per episode, whatever else is in the batch
    lo, _ = make_controller("random_hold").HOLD_STEPS
    held = []
    for run in a.commands:
        for wheel in run.T:
            change = np.flatnonzero(np.diff(wheel)) + 1
            held += np.diff(np.concatenate([[0], change])).tolist()  # run lengths before each change
    assert min(held) >= lo and np.mean(held) > 2 * lo  # a redraw may repeat the code: runs can be longer
    counts = np.bincount(a.commands.ravel(), minlength=4) / a.commands.size
    assert np.all(counts > 0.1)
    # what `random` never shows the model: a wheel's pressure near zero for 0.3 s or more while the driver brakes
    def longest_release_s(tr):
        low = np.stack([(tr.channel(f"p_{w}") < 0.5) & (tr.channel("f_brake") > 100) for w in ("fl", "fr", "rl", "rr")])
        run = best = np.zeros(low.shape[:2])
        for k in range(low.shape[-1]):
            run = np.where(low[..., k], run + 1, 0)
            best = np.maximum(best, run)
        return best.max() * tr.dt_frame

    assert longest_release_s(a) >= 0.3 > 0.15 >= longest_release_s(_run("high_adhesion_straight", 40, "random",
                                                                         seeds=(5, 6)))


def test_same_seed_same_outputs_and_batch_equals_single_runs():
    names = [("split_friction_straight", 40), ("low_adhesion_straight", 55), ("high_adhesion_curve", 30)]
    specs = [make_episode(n, v, seed=10 + i) for i, (n, v) in enumerate(names)]
    batch = run_episodes(specs, make_controller("abs"))
    again = run_episodes(specs, make_controller("abs"))
    assert np.array_equal(batch.frames, again.frames) and np.array_equal(batch.truth, again.truth)
    for i, spec in enumerate(specs):
        single = run_episodes([spec], make_controller("abs"))
        n = int(single.n_frames[0])
        assert n == batch.n_frames[i]
        assert np.array_equal(single.frames[0, :n], batch.frames[i, :n])
        assert np.array_equal(single.commands[0, : n // 2], batch.commands[i, : n // 2])


def test_jit_kernel_equals_the_interpreted_kernel():
    spec = make_episode("split_friction_straight", 40, seed=3, t_brake_s=0.1)
    sims = [BrakingSim(jit=True), BrakingSim(jit=False)]
    obs = [s.reset([spec]) for s in sims]
    u = np.array([[3, 1, 2, 0]])
    for _ in range(8):
        obs = [s.step(u) for s in sims]
    assert np.allclose(obs[0], obs[1], rtol=0, atol=1e-9)
    assert np.allclose(sims[0].state, sims[1].state, rtol=0, atol=1e-9)


def test_states_stay_physical():
    tr = _run("split_friction_straight", 60, "random", seeds=(1, 2))
    truth = tr.truth
    assert np.isfinite(truth).all()
    w = truth[..., [TRUTH_CHANNELS.index(c) for c in WHEEL_SPEEDS]]
    p = truth[..., [TRUTH_CHANNELS.index(f"p_{x}") for x in ("fl", "fr", "rl", "rr")]]
    pm = truth[..., TRUTH_CHANNELS.index("pm")]
    assert w.min() >= 0.0 and p.min() >= 0.0
    assert p.max() <= pm.max() + 1e-9  # wheel pressure never exceeds what the master cylinder delivered
    v = tr.channel("v")
    assert (np.diff(v, axis=1) <= 0.05).all()  # braking never speeds the car up (beyond float noise)


def test_load_transfers_forward_under_braking_and_the_body_pitches_nose_down():
    tr = _run("high_adhesion_straight", 100, "abs")
    ax = tr.channel("ax")[0]
    pitch_rate = tr.channel("pitch_rate")[0]
    i = np.argmin(ax)
    assert ax[i] < -8.0  # ~1 g
    on = np.flatnonzero(tr.channel("f_brake")[0] > 30)[0]
    assert pitch_rate[on: on + 30].max() > 0.02  # nose dives at brake onset (ISO: pitch + nose down)


def test_a_car_that_never_stops_is_recorded_whole_and_reported_as_not_stopped():
    class Release(make_controller("no_control").__class__):
        def act(self, obs):
            return np.full((obs.shape[0], 4), 2)  # dump every wheel, always: no braking at all

    tr = run_episodes([make_episode("high_adhesion_straight", 40.0, seed=1)], Release(), t_max=3.0)
    assert tr.n_frames[0] == tr.frames.shape[1]
    m = tr.metrics(0)
    assert not m.stopped and m.distance_m > 25.0


def test_random_hold_all_releases_all_four_wheels_together_which_per_wheel_holds_do_not():
    def all_released_s(tr):  # longest time every wheel's pressure is near zero while the driver brakes
        low = np.stack([tr.channel(f"p_{w}") < 0.5 for w in ("fl", "fr", "rl", "rr")]).all(0)
        low &= tr.channel("f_brake") > 100
        run = best = np.zeros(low.shape[0])
        for k in range(low.shape[-1]):
            run = np.where(low[:, k], run + 1, 0)
            best = np.maximum(best, run)
        return best.max() * tr.dt_frame

    together = _run("high_adhesion_straight", 40, "random_hold_all", seeds=(5, 6))
    assert (together.commands == together.commands[..., :1]).all()  # one code for the four wheels
    assert np.mean(np.diff(together.commands[0, :, 0]) != 0) < 1 / 5  # still held, a change at most every 5 steps
    assert all_released_s(together) >= 0.3
    assert all_released_s(_run("high_adhesion_straight", 40, "random_hold", seeds=(5, 6))) < 0.1
