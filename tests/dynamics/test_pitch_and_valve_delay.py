"""Two parts of the physics graph that the simulated car has and the instantaneous equations missed
(``dynamics.pitch``, ``dynamics.valve_delay``): the wheel loads follow the body's pitch, which lags and overshoots
the deceleration, and a valve code acts part of a step late."""

import pytest
import torch

from pipeline.contract import OBS_CHANNELS, Valve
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
    assert torch.equal(model.advance(state, nxt)["u_prev"], u)
    before = _obs(40.0, p=2.0, n=1)
    assert float(nxt[0, I_P[0]]) != float(before[0, I_P[0]])  # the codes reach the pressures
