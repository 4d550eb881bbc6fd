"""Two parts of the physics graph that the simulated car has and the instantaneous equations missed
(``dynamics.pitch``, ``dynamics.valve_delay``): the wheel loads follow the body's pitch, which lags and overshoots
the deceleration, and a valve code acts part of a step late."""

import pytest
import torch

from pipeline.contract import OBS_CHANNELS, Valve
from pipeline.dynamics import hydraulics
from pipeline.dynamics.env import ModelEnv
from pipeline.dynamics.graph import PHYSICS_GRAPH
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.physics import PREDICTS, BrakingPhysics
from tests.dynamics.test_physics import I_AX, I_P, _obs, _world

I_FB = OBS_CHANNELS.index("f_brake")


def _window(ax_steps, v_kmh=40.0):
    """A window ``(1, h, 18)`` of readings at ``v_kmh`` whose accelerometer reads ``ax_steps`` (m/s²)."""
    w = _obs(v_kmh, n=len(ax_steps))[None]
    w[0, :, I_AX] = torch.tensor(ax_steps)
    return w


@torch.no_grad()
def test_the_body_pitches_late_so_a_sudden_deceleration_loads_the_front_later():
    ph = BrakingPhysics(worlds=1, sensor_lag=True, pitch=True)
    steady = ph.initial_truth(_window([-8.0] * 80))
    sudden = ph.initial_truth(_window([0.0] * 79 + [-8.0]))
    assert steady.shape == (1, 7)
    kappa = float(ph.pitch_gains()[2])
    assert float(steady[0, 5]) == pytest.approx(-8.0 / (1 + kappa), rel=0.02)  # settled after 1.6 s
    assert abs(float(sudden[0, 5])) < 0.5  # one step after the onset the body has hardly moved
    # the state follows the car's own deceleration with the suspension's overshoot: from rest under a full stop
    x, rate = torch.zeros(1), torch.zeros(1)
    wn, zeta, _ = ph.pitch_gains()
    trace = []
    for _ in range(100):
        x, rate = ph._suspension(x, rate, torch.tensor([-9.0]), wn, zeta, 0.004)
        trace.append(float(x))
    assert trace[2] > -1.0 and min(trace) < -9.0 * 1.05  # late, then past the deceleration (damping 0.5)


@torch.no_grad()
def test_the_accelerometer_reads_gravity_through_the_pitch_and_the_roll_out_carries_it():
    ph = BrakingPhysics(worlds=1, sensor_lag=True, pitch=True)
    obs = _obs(40.0, p=8.0)
    truth = ph.initial_truth(_window([-8.0] * 80))
    flat = ph.initial_truth(_window([0.0] * 80))
    pitched, nxt_truth = ph(obs, obs.clone(), _world(), truth)
    level, _ = ph(obs, obs.clone(), _world(), flat)
    assert nxt_truth.shape == (1, 7)
    ax = PREDICTS.index("ax")
    dv_gap = float(pitched[0, ax] - level[0, ax])
    kappa = float(ph.pitch_gains()[2])
    # same pressures, so nearly the same deceleration; the tilted sensor adds kappa times the pitched state
    assert dv_gap == pytest.approx(kappa * float(nxt_truth[0, 5]), abs=0.1)
    assert dv_gap < -0.2


@torch.no_grad()
def test_a_pitched_body_loads_the_front_wheels_and_unloads_the_rear():
    """Slipping wheels under the pitch of a steady stop: the front tyres carry more, so their force spins the front
    wheels back towards the car's speed faster than a level body's would, and the rear ones slower."""
    ph = BrakingPhysics(worlds=1, sensor_lag=True, pitch=True)
    obs = _obs(40.0, p=6.0, wheel=[34.0, 34.0, 34.0, 34.0])
    pitched_state = ph.initial_truth(_window([-9.0] * 80))
    flat_state = ph.initial_truth(_window([0.0] * 80))
    pitched_state[:, :5], flat_state[:, :5] = pitched_state[:, :5].clone(), pitched_state[:, :5].clone()
    pitched = ph(obs, obs.clone(), _world(), pitched_state)[0][0, :4]
    flat = ph(obs, obs.clone(), _world(), flat_state)[0][0, :4]
    assert (pitched[:2] > flat[:2] + 0.05).all() and (pitched[2:] < flat[2:] - 0.05).all()
    with pytest.raises(ValueError, match="7 columns"):
        ph(obs, obs.clone(), _world(), pitched_state[:, :5])


@torch.no_grad()
def test_a_valve_code_acts_the_delays_share_of_a_step_late():
    ph = BrakingPhysics(worlds=1, valve_delay=True)
    obs = _obs(40.0, p=5.0)
    nxt = obs.clone()
    nxt[:, I_FB] = 400.0
    dec = torch.full((1, 4), int(Valve.DECREASE))
    inc = torch.full((1, 4), int(Valve.INCREASE))
    only_inc, only_dec = ph.pressures(obs, nxt, inc), ph.pressures(obs, nxt, dec)
    ph.delay_raw.fill_(-20.0)  # no delay: the step's own code
    assert torch.allclose(ph.pressures(obs, nxt, inc, dec), only_inc)
    ph.delay_raw.fill_(20.0)  # a whole step late: the previous code
    assert torch.allclose(ph.pressures(obs, nxt, inc, dec), only_dec)
    ph.delay_raw.fill_(0.0)  # half a step: in between
    half = ph.pressures(obs, nxt, inc, dec)
    assert (only_dec < half).all() and (half < only_inc).all()
    assert float(ph.delay()) == pytest.approx(0.5)
    # the previous code acts first: 3 of 5 sub-steps of decrease, then 2 of increase
    ph.delay_raw.fill_(float(torch.logit(torch.tensor(0.6))))
    k = (ph.orifice0 * ph.log_orifice.exp())[[0, 0, 1, 1]]
    pm = hydraulics.master(nxt[:, I_FB], *(ph.mc0 * ph.log_mc.exp()))
    p = obs[:, I_P]
    for code in (dec, dec, dec, inc, inc):
        p = hydraulics.valve_step(p, pm, k, code, 0.004)
    assert torch.allclose(ph.pressures(obs, nxt, inc, dec), p, atol=1e-5)
    assert not torch.allclose(ph.pressures(obs, nxt, dec, inc), p, atol=1e-3)


@torch.no_grad()
def test_the_model_carries_the_previous_codes_and_saves_both_switches():
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a",), sensor_lag=True, pitch=True,
                      valve_delay=True)
    model = DynamicsModel(cfg)
    assert ModelConfig.from_json(cfg.to_json()) == cfg
    window = _obs(40.0, p=2.0, n=4)[None].repeat(2, 1, 1)
    state = model.warm_up(window)
    assert (state["u_prev"] == int(Valve.NO_CONTROL)).all() and state["truth"].shape == (2, 7)
    u = torch.tensor([[2, 2, 1, 1], [0, 0, 0, 0]])
    nxt, _, _ = model.predict(state, window[:, -1], u, window[:, -1])
    carried = model.advance(state, nxt)["u_prev"]
    assert torch.equal(carried, u)
    u[:] = 3
    assert not torch.equal(carried, u)  # a copy: the caller may reuse its tensor
    braking = window.clone()
    braking[:, :, I_FB] = 400.0
    held = model.warm_up(braking)
    held["u_prev"] = torch.full((2, 4), int(Valve.HOLD))
    free = model.warm_up(braking)
    hold = torch.full((2, 4), int(Valve.HOLD))
    after_hold = model.predict(held, braking[:, -1], hold, braking[:, -1])[0]
    after_free = model.predict(free, braking[:, -1], hold, braking[:, -1])[0]
    assert (after_free[:, I_P] > after_hold[:, I_P] + 0.1).all()  # no control before: pressure still rose


class _Episodes:
    """Two recorded episodes with codes of their own (``EpisodeSet``'s fields that ``ModelEnv`` reads)."""

    def __init__(self):
        self.obs = _obs(40.0, p=2.0, n=12)[None].repeat(2, 1, 1)
        self.obs[:, :, I_FB] = 400.0
        self.u = torch.stack([torch.full((12, 4), int(Valve.DECREASE)), torch.full((12, 4), int(Valve.HOLD))])
        self.length = torch.tensor([12, 12])
        self.ids = ["a", "b"]


@torch.no_grad()
def test_the_model_environment_starts_from_the_recorded_previous_code():
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a",), sensor_lag=True, pitch=True,
                      valve_delay=True)
    env = ModelEnv(DynamicsModel(cfg), _Episodes(), h=4, batch=2)
    env.reset_at(torch.tensor([0, 1]), torch.tensor([5, 7]))
    assert env.state["u_prev"].tolist() == [[int(Valve.DECREASE)] * 4, [int(Valve.HOLD)] * 4]
    env.reset_at(torch.tensor([1]), torch.tensor([6]), idx=torch.tensor([0]))
    assert env.state["u_prev"].tolist() == [[int(Valve.HOLD)] * 4] * 2
    assert env.state["truth"].shape == (2, 7)


def test_the_fitted_timing_starts_where_the_bus_puts_it_and_saves_and_loads():
    """``dynamics.timing``: the ground speed read 16 ms and the wheels 6 ms after the pressures, a code acting 7 ms
    into its step (the decoded test car's; ``bench/RESULTS.md``) are where the fit starts; without it half a step
    each."""
    from pipeline.config import load_params
    from pipeline.dynamics.stage_params import dynamics_config
    from pipeline.schema import ConfigError

    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a",), sensor_lag=True, valve_delay=True,
                      timing=(16.0, 6.0, 7.0))
    back = DynamicsModel(ModelConfig.from_json(cfg.to_json())).physics
    with torch.no_grad():
        assert (20.0 * back.lags()).tolist() == pytest.approx([16.0, 6.0], abs=1e-4)
        assert 20.0 * float(back.delay()) == pytest.approx(7.0, abs=1e-4)
        plain = BrakingPhysics(1, sensor_lag=True, valve_delay=True)
        assert (20.0 * plain.lags()).tolist() == [10.0, 10.0] and 20.0 * float(plain.delay()) == 10.0
    params = load_params("params.yaml")
    params["dynamics"].update(graph="physics", timing={"ground_speed_ms": 16.0, "wheels_ms": 6.0, "valve_ms": 7.0})
    assert dynamics_config(params).timing_start() == (16.0, 6.0, 7.0)
    for bad, message in (({"ground_speed_ms": 15.5}, "not a mapping of ground_speed_ms, wheels_ms, valve_ms"),
                         ({"ground_speed_ms": 15.5, "wheels_ms": 0, "valve_ms": 25}, "wheels_ms, valve_ms must be")):
        params["dynamics"]["timing"] = bad
        with pytest.raises(ConfigError, match=message) as e:
            dynamics_config(params)
        assert "\n" not in str(e.value).strip()

