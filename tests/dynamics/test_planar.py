"""The body in the plane (``pipeline/dynamics/planar.py``, ``dynamics.planar``) and the coupled sub-step: the
tyre's combined slip is the car's, a car on split friction turns to its high side and slides, and with the car's
own parameters the graph brakes as the simulated car does from the onset (``bench/graph_rung.py``)."""

import numpy as np
import pytest
import torch

from pipeline.contract import OBS_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS
from pipeline.dynamics import checkpoint, planar
from pipeline.dynamics.data import lateral_speed
from pipeline.dynamics.datasheet import DataSheet
from pipeline.dynamics.graph import PHYSICS_GRAPH, graph_for
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.physics import PREDICTS, BrakingPhysics
from pipeline.evaluate.rung import distance_ratio, true_graph, world_row
from pipeline.sim.controllers import make_controller
from pipeline.sim.params import VehicleParams
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode
from pipeline.sim.tyre import SURFACES, tyre_forces

I_V, I_W, I_P = (OBS_CHANNELS.index("v"), [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS],
                 [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS])
SHEET = DataSheet.from_mapping(VehicleParams().data_sheet())


def test_the_combined_slip_is_the_cars_friction_ellipse():
    asphalt = SURFACES["dry_asphalt"]
    ph = BrakingPhysics(worlds=1)
    world = torch.tensor([[asphalt.c1] * 2 + [asphalt.c2] * 2 + [asphalt.c3 / asphalt.c1] * 2]).repeat(5, 1)
    sx = torch.tensor([[0.02, 0.1, 0.5, 1.0]] * 5) * torch.linspace(0.2, 1.0, 5)[:, None]
    sy = torch.tensor([[0.0, 0.05, 0.2, 0.4]] * 5)
    along, across, stiffness = planar.combined_slip(lambda m: ph.tyre(m, world), sx, sy)
    for i in range(5):
        for j in range(4):  # the simulator's tyre, 1 N of load, k_y = 1 (sy is already the scaled lateral slip)
            fx, fy, k = tyre_forces(asphalt.c1, asphalt.c2, asphalt.c3, 1.0, float(sx[i, j]), float(sy[i, j]), 1.0)
            assert float(along[i, j]) == pytest.approx(-fx, rel=1e-4, abs=1e-6)
            assert float(across[i, j]) == pytest.approx(-fy, rel=1e-4, abs=1e-6)
            assert float(stiffness[i, j]) == pytest.approx(k, rel=1e-4, abs=1e-5)  # the implicit wheel step's


def _split_step(ph: BrakingPhysics, steps: int) -> torch.Tensor:
    """``steps`` 20 ms steps at 60 km/h, 8 MPa on every wheel, high friction on the left; the carried state."""
    obs = torch.zeros(1, len(OBS_CHANNELS))
    obs[:, I_V], obs[:, I_W], obs[:, I_P] = 60.0, 58.0, 8.0
    world = torch.tensor([[1.2, 0.4, 24.0, 38.0, 0.4, 0.3]])
    st = torch.tensor([[60 / 3.6] + [58 / 3.6] * 4 + [0.0, 0.0]])
    with torch.no_grad():
        for _ in range(steps):
            out, st = ph(obs, obs.clone(), world, st)
            obs = obs.clone()
            for name in PREDICTS:
                obs[:, OBS_CHANNELS.index(name)] = out[:, PREDICTS.index(name)]
    return st, obs


def test_a_car_in_the_plane_turns_to_its_high_side_on_split_friction_and_slides():
    ph = BrakingPhysics(worlds=1, known=SHEET.gains(), planar=True, coupled=True)
    st, obs = _split_step(ph, 40)
    assert float(obs[0, OBS_CHANNELS.index("yaw_rate")]) > 0.05  # rad/s, to the left: the high side
    assert abs(float(st[0, -2])) > 0.05  # m/s: the car slides sideways
    straight = BrakingPhysics(worlds=1, known=SHEET.gains(), planar=True, coupled=True)
    obs = torch.zeros(1, len(OBS_CHANNELS))
    obs[:, I_V], obs[:, I_W], obs[:, I_P] = 60.0, 58.0, 8.0
    st = torch.tensor([[60 / 3.6] + [58 / 3.6] * 4 + [0.0, 0.0]])
    with torch.no_grad():
        out, st = straight(obs, obs.clone(), torch.tensor([[1.0, 1.0, 24.0, 24.0, 0.4, 0.4]]), st)
    assert float(out[0, PREDICTS.index("yaw_rate")]) == pytest.approx(0.0, abs=1e-6)
    assert float(st[0, -2]) == pytest.approx(0.0, abs=1e-6)


def test_a_planar_graph_needs_the_data_sheet():
    with pytest.raises(ValueError, match="data sheet"):
        BrakingPhysics(worlds=1, planar=True)


def test_a_planar_model_carries_the_lateral_state_and_saves_and_loads(tmp_path):
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=graph_for("physics", True), worlds=("a",), known=SHEET.gains(),
                      planar=True, coupled=True, pitch=True, sensor_lag=True)
    model = DynamicsModel(cfg).eval()
    window = torch.zeros(2, 4, len(OBS_CHANNELS))
    window[..., I_V], window[..., I_W] = 40.0, 39.0
    window[1, :, OBS_CHANNELS.index("ay")] = 2.0  # m/s², no yaw: the car gains lateral speed, 2 x 3 steps x 20 ms
    with torch.no_grad():
        model.physics.log_corner.fill_(0.3)
        state = model.warm_up(window)
        assert state["truth"].shape == (2, 9)
        assert float(state["truth"][1, 7]) == pytest.approx(0.12, abs=1e-6) and float(state["truth"][0, 7]) == 0.0
        assert float(state["truth"][1, 8]) == pytest.approx(2.0)
        checkpoint.save(model, tmp_path / "m")
        back = checkpoint.load(tmp_path / "m")
        assert back.cfg.planar and back.cfg.coupled and float(back.physics.log_corner) == pytest.approx(0.3)
        u = torch.full((2, 4), 3)
        again = back.predict(back.warm_up(window), window[:, -1], u, window[:, -1])[0]
        ref = model.predict(model.warm_up(window), window[:, -1], u, window[:, -1])[0]
    assert torch.allclose(again, ref)


@pytest.mark.parametrize("controller, surface, scenario, tolerance", [
    ("rule", "high", "high_adhesion_straight", 0.01),
    ("abs", "high", "high_adhesion_straight", 0.01),
    ("abs", "split", "split_friction_straight", 0.02),
    ("rule", "split", "split_friction_straight", 0.07),  # the car spins 47°: 1.27 without the plane
])
def test_with_the_cars_parameters_the_graph_stops_where_the_car_does(controller, surface, scenario, tolerance):
    trace = run_episodes([make_episode(scenario, 40.0, seed=0)], make_controller(controller))
    truth = trace.truth[0, :trace.n_frames[0]:2, :len(OBS_CHANNELS)]
    ratio = distance_ratio(true_graph(5, True, True, True), truth, world_row(surface))
    assert ratio == pytest.approx(1.0, abs=tolerance)
    assert np.isfinite(ratio)


def test_the_recorded_readings_carry_the_cars_lateral_speed_from_the_straight():
    """On split friction the car turns to its high side and slides: the lateral speed summed from the episode's
    start over the measured (noisy, late) accelerometer and yaw-rate readings is the simulated car's own."""
    trace = run_episodes([make_episode("split_friction_straight", 40.0, seed=0)], make_controller("rule"))
    n = int(trace.n_frames[0])
    frames = torch.tensor(trace.frames[:, :n:2], dtype=torch.float32)  # the 50 Hz samples the decoder keeps
    vy_true = trace.channel("vy")[0, :n:2]
    onset = int(np.argmax(trace.channel("f_brake")[0, :n:2] > 0))
    stop = int(np.argmax(trace.channel("v")[0, :n:2] < 5.0))  # km/h: the car slides sideways while it runs
    vy = lateral_speed(frames)[0].numpy()
    assert np.abs(vy_true[onset:stop]).max() > 1.0  # the car does slide (m/s): a test on a straight line proves little
    assert np.abs(vy[onset:stop] - vy_true[onset:stop]).max() < 0.15 * np.abs(vy_true[onset:stop]).max()
    assert np.abs(vy[:onset]).max() < 0.05
    assert vy[-1] == 0.0  # standing: the slide is over


def test_in_the_plane_the_chassis_predicts_the_lateral_acceleration_and_a_wrong_graph_is_refused():
    model = DynamicsModel(ModelConfig(h=4, hidden=8, fc=(8,), graph=graph_for("physics", True), worlds=("a",),
                                      known=SHEET.gains(), planar=True)).eval()
    window = torch.zeros(1, 4, len(OBS_CHANNELS))
    window[..., I_V], window[..., I_W] = 40.0, 40.0
    window[..., OBS_CHANNELS.index("steer")] = 1.0  # rad at the wheel over the ratio: the car turns and corners
    with torch.no_grad():
        model.physics.log_corner.fill_(0.0)
        state = model.warm_up(window, lateral=torch.tensor([-0.5]))  # sliding right: the tyres push it left
        assert float(state["truth"][0, 5]) == pytest.approx(-0.5)
        nxt = model.predict(state, window[:, -1], torch.full((1, 4), 3), window[:, -1])[0]
        chassis = model.physics(window[:, -1], window[:, -1], model.physics.worlds(), state["truth"])[0]
    assert float(nxt[0, OBS_CHANNELS.index("ay")]) == pytest.approx(float(chassis[0, -1]))
    assert float(chassis[0, -1]) > 0.5  # m/s²: the slip angle's lateral force on a car sliding right
    with pytest.raises(ValueError, match="PLANAR_PREDICTS"):
        DynamicsModel(ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a",), known=SHEET.gains(),
                                  planar=True))


def test_a_wheel_rolling_straight_has_a_finite_gradient():
    """A standing or free-rolling wheel has no slip at all: the combined slip's gradient there is finite (an
    infinite one, from the slip's norm, turns a whole fit to NaN)."""
    sx, sy = torch.zeros(2, 4, requires_grad=True), torch.zeros(2, 4, requires_grad=True)
    world = world_row("high").expand(2, 6)
    along, across, stiff = planar.combined_slip(lambda m: BrakingPhysics(1).tyre(m, world), sx, sy)
    (along.sum() + across.sum() + stiff.sum()).backward()
    assert torch.isfinite(sx.grad).all() and torch.isfinite(sy.grad).all()
    assert float(along.detach().abs().max()) == 0.0
    assert float(sx.grad.min()) > 0.0  # the curve's slope at 0, not 0 or NaN


def test_a_model_environment_in_the_plane_starts_from_the_runs_lateral_speed():
    """A policy trained in the model starts anywhere in a recorded run: in the plane it starts from the car's
    lateral speed there, summed from the run's start, not from the window's (where the car may already slide)."""
    from pipeline.dynamics.data import EpisodeSet
    from pipeline.dynamics.env import ModelEnv

    t = 40
    obs = torch.zeros(1, t, len(OBS_CHANNELS))
    obs[..., I_V], obs[..., I_W] = 40.0, 40.0
    obs[:, 10:, OBS_CHANNELS.index("ay")] = 1.0  # m/s², no yaw: from step 10 the car slides left at 0.02 m/s a step
    model = DynamicsModel(ModelConfig(h=4, hidden=8, fc=(8,), graph=graph_for("physics", True), worlds=("a",),
                                      known=SHEET.gains(), planar=True)).eval()
    env = ModelEnv(model, EpisodeSet(["a"], obs, torch.full((1, t, 4), 3), torch.tensor([t])), h=4, batch=1)
    env.reset_at(torch.tensor([0]), torch.tensor([30]))
    assert float(env.state["truth"][0, 5]) == pytest.approx(0.02 * 20, abs=1e-5)  # steps 10..29: 20 x 0.02 m/s
