"""The physics graph (``pipeline/dynamics/physics.py``): what the braking car's equations guarantee whatever the
fit — released brakes cannot decelerate the car beyond its resistance, a locked wheel slides below the friction
peak, a model episode is one recorded world — and that the fit tells the surfaces apart."""

import pytest
import torch

from pipeline.contract import OBS_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS, G, Valve
from pipeline.dynamics import checkpoint
from pipeline.dynamics.graph import PHYSICS_GRAPH, topological_order
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.physics import INIT, PREDICTS, BrakingPhysics
from pipeline.dynamics.train import rollout_loss

I_V, I_AX = OBS_CHANNELS.index("v"), OBS_CHANNELS.index("ax")
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]
I_P = [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS]


@pytest.fixture
def no_grad():
    with torch.no_grad():
        yield


def _obs(v_kmh=40.0, p=0.0, wheel=None, n=1):
    o = torch.zeros(n, len(OBS_CHANNELS))
    o[:, I_V] = v_kmh
    o[:, I_W] = v_kmh if wheel is None else torch.as_tensor(wheel, dtype=torch.float32)
    o[:, I_P] = p
    return o


def _world(mu=(1.0, 1.0), n=1):
    return torch.tensor([list(mu)] * n)


def test_released_brakes_decelerate_the_car_by_its_resistance_only(no_grad):
    ph = BrakingPhysics(worlds=1)
    obs = _obs(40.0)
    out, _ = ph(obs, obs.clone(), _world())
    v1, ax = out[0, PREDICTS.index("v")], out[0, PREDICTS.index("ax")]
    c0, c2 = INIT["c0"], INIT["c2"]
    resist = c0 + c2 * (40 / 3.6) ** 2
    assert float(ax) == pytest.approx(-resist, abs=0.05)  # no slip, no tyre force: rolling resistance and drag
    assert float(v1) == pytest.approx(40.0 - 3.6 * resist * 0.02, abs=0.01)
    assert torch.allclose(out[0, :4], torch.full((4,), float(v1)), atol=0.05)  # the wheels roll with the car


def test_a_locked_wheel_slides_below_the_friction_peak_and_cannot_turn_backwards(no_grad):
    ph = BrakingPhysics(worlds=1)
    world = _world(mu=(1.0, 1.0))
    obs = _obs(40.0, p=0.0)
    for _ in range(30):  # 0.6 s at 15 MPa on every wheel
        nxt = obs.clone()
        nxt[:, I_P] = 15.0
        out, _ = ph(obs, nxt, world)
        obs = nxt
        obs[:, I_W], obs[:, I_V], obs[:, I_AX] = out[:, :4], out[:, 4], out[:, 5]
    assert (obs[0, I_W] == 0.0).all()  # locked, not negative
    a, b = 25.0, 0.4  # the tyre shape's starting values (SHAPE_INIT)
    locked_decel = G * (1.0 - torch.exp(torch.tensor(-a)) - b)  # mu(1) of the world
    peak_s = torch.log(torch.tensor(a / b)) / a
    peak_decel = G * (1.0 - torch.exp(-a * peak_s) - b * peak_s)
    assert -float(obs[0, I_AX]) == pytest.approx(float(locked_decel) + INIT["c0"], rel=0.05)
    assert -float(obs[0, I_AX]) < 0.7 * float(peak_decel)


def test_a_lower_friction_world_brakes_less_and_split_friction_turns_the_car_to_its_high_side(no_grad):
    ph = BrakingPhysics(worlds=1)
    obs = _obs(40.0, p=2.0, wheel=[38.0] * 4)  # slip 0.05 on every wheel
    nxt = obs.clone()
    high, low = ph(obs, nxt, _world((1.0, 1.0)))[0], ph(obs, nxt, _world((0.3, 0.3)))[0]
    assert float(low[0, 5]) > float(high[0, 5])  # ax: less deceleration on the lower-friction world
    split = ph(obs, nxt, _world((1.0, 0.3)))[0]
    assert float(split[0, 0]) > float(split[0, 1])  # the left wheel is held at speed by more tyre force
    yaw = PREDICTS.index("yaw_rate")
    assert float(high[0, yaw]) == 0.0 and float(split[0, yaw]) > 0.0  # the high-friction left side turns it left
    mirrored = ph(obs, nxt, _world((0.3, 1.0)))[0]
    assert float(mirrored[0, yaw]) == pytest.approx(-float(split[0, yaw]))


def test_the_hydraulics_follow_the_valve_codes_and_the_master_cylinder(no_grad):
    """Hold keeps the pressure, decrease empties the wheel towards 0, increase builds towards the master cylinder
    and never above it, no control follows the master both ways (the valve codes of the data contract)."""
    ph = BrakingPhysics(worlds=1)
    obs = _obs(40.0, p=5.0)
    nxt = obs.clone()
    nxt[:, OBS_CHANNELS.index("f_brake")] = 400.0  # master 0.03 * (400 - 10) = 11.7 MPa at the starting gains
    codes = torch.tensor([[int(Valve.HOLD), int(Valve.INCREASE), int(Valve.DECREASE), int(Valve.NO_CONTROL)]])
    p = ph.pressures(obs, nxt, codes)[0]
    assert float(p[0]) == 5.0 and 5.0 < float(p[1]) < float(p[3]) <= 11.7 and 0.0 <= float(p[2]) < 5.0
    nxt[:, OBS_CHANNELS.index("f_brake")] = 0.0  # pedal released: the master is empty
    p = ph.pressures(obs, nxt, codes)[0]
    assert float(p[1]) == 5.0 and float(p[3]) < 5.0  # increase cannot lower it, no control empties it
    many = obs.clone()
    for _ in range(50):  # 1 s of decrease from 5 MPa
        many[:, I_P] = ph.pressures(many, many, torch.full((1, 4), int(Valve.DECREASE)))
    assert (many[0, I_P] < 0.1).all()
    assert torch.equal(ph.equation("hydraulics", obs, nxt, codes, None)[0], ph.pressures(obs, nxt, codes))
    with pytest.raises(ValueError, match="unknown physics equations 'tyres'; known: hydraulics, chassis"):
        ph.equation("tyres", obs, nxt, codes, None)


def test_each_model_episode_draws_one_recorded_world_from_the_pool(no_grad):
    ph = BrakingPhysics(worlds=3)
    with torch.no_grad():
        ph.world.copy_(torch.log(torch.tensor([[1.25, 1.25], [0.5, 0.5], [1.25, 0.5]])))
    gen = torch.Generator().manual_seed(0)
    drawn = ph.draw(64, gen, torch.device("cpu"))
    rows = {tuple(round(float(x), 3) for x in d) for d in drawn}
    assert rows == {(1.0, 1.0), (0.4, 0.4), (1.0, 0.4)}  # each draw one whole world, every one drawn, no blend
    ph.use_worlds(torch.tensor([1]))
    assert torch.allclose(ph.draw(8, gen, torch.device("cpu"))[:, :2], torch.tensor(0.4))
    ph.use_worlds(None)
    mean = ph.draw(2, None, torch.device("cpu"))  # no generator: the pool's mean (open-loop replay)
    assert float(mean[0, 0]) == pytest.approx((1.0 + 0.4 + 1.0) / 3)


def test_a_physics_graph_model_rolls_out_saves_and_loads(tmp_path, no_grad):
    assert [n.name for n in topological_order(PHYSICS_GRAPH)] == ["hydraulics", "chassis", "body"]
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a", "b"))
    model = DynamicsModel(cfg).eval()
    window = _obs(30.0, n=2)[:, None].repeat(1, 4, 1)
    window[..., OBS_CHANNELS.index("f_brake")] = 300.0
    gen = torch.Generator().manual_seed(1)
    state = model.warm_up(window, generator=gen)
    u = torch.full((2, 4), 3)
    nxt, mean, log_std = model.predict(state, window[:, -1], u, window[:, -1])
    assert mean.shape == (2, 15) and (nxt[:, I_V] >= 0).all() and (nxt[:, I_W] >= 0).all()
    assert set(model.advance(state, nxt)) == {"body", "world"}
    with pytest.raises(ValueError, match="needs each window's world"):
        rollout_loss(model, window.repeat(1, 2, 1), torch.full((2, 8, 4), 3), torch.ones(2, 4, dtype=torch.bool))
    model.physics.world.copy_(torch.tensor([[0.2, -0.3], [-0.5, 0.1]]))  # fitted-looking values, not the start
    model.physics.log_orifice.copy_(torch.full((2, 3), 0.4))
    checkpoint.save(model, tmp_path / "m")
    back = checkpoint.load(tmp_path / "m")
    assert back.cfg.worlds == ("a", "b") and back.cfg.physics
    state["world"] = back.physics.worlds(torch.tensor([0, 1]))
    again = back.predict(dict(state), window[:, -1], u, window[:, -1])[0]
    ref = model.predict(dict(state), window[:, -1], u, window[:, -1])[0]
    assert torch.allclose(again, ref)


def test_late_sensors_read_the_car_behind_and_the_roll_out_carries_the_car_itself(no_grad):
    """With ``sensor_lag`` the tyre sees the car's own slip and the channels read it late: at a lag of one step
    the speed read at t+1 is the car's at t; a roll-out carries the car's speeds step to step (``truth``), and
    a model without the lag reads the car as it is."""
    ph = BrakingPhysics(worlds=1, sensor_lag=True)
    ph.lag_raw.copy_(torch.tensor([30.0, 0.0]))  # ground speed one whole step late, wheels half a step
    assert torch.allclose(ph.lags(), torch.tensor([1.0, 0.5]))
    obs = _obs(40.0, p=8.0, wheel=[36.0] * 4)
    truth = torch.tensor([[40.0, 36.0, 36.0, 36.0, 36.0]]) / 3.6
    out, after = ph(obs, obs.clone(), _world(), truth)
    v_read, w_read = out[0, PREDICTS.index("v")], out[0, :4]
    assert float(v_read) == pytest.approx(40.0, abs=1e-4) and float(after[0, 0]) * 3.6 < 40.0 - 0.1  # braking
    assert torch.allclose(w_read, (after[0, 1:] * 3.6 + 36.0) / 2)  # halfway between then and now
    window = torch.stack([_obs(40.4, wheel=[40.2] * 4)[0], _obs(40.0, wheel=[40.0] * 4)[0]])[None]
    start = ph.initial_truth(window) * 3.6  # readings falling by 0.4 / 0.2 km/h a step: the car is ahead of them
    assert torch.allclose(start, torch.tensor([[39.6, 39.9, 39.9, 39.9, 39.9]]), atol=1e-4)
    assert torch.equal(BrakingPhysics(worlds=1).lags(), torch.zeros(2))
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a",), sensor_lag=True)
    model = DynamicsModel(cfg).eval()
    window = _obs(30.0, p=6.0, wheel=[27.0] * 4)[:, None].repeat(1, 4, 1)
    state = model.warm_up(window, generator=torch.Generator().manual_seed(0))
    nxt = model.predict(state, window[:, -1], torch.full((1, 4), 3), window[:, -1])[0]
    carried = model.advance(state, nxt)
    assert set(carried) == {"body", "world", "truth"} and torch.equal(carried["truth"], state["truth_next"])
    assert ModelConfig.from_json(cfg.to_json()).sensor_lag


def test_the_fit_tells_the_surfaces_apart_and_each_surface_draws_its_own_worlds(dataset, episodes, norm, seeded):
    """Fitted on the small dataset (asphalt rule, asphalt random, wet-basalt random), both asphalt runs' worlds
    carry more friction than the basalt run's; a surface's closed loop draws only its own runs' worlds, and a run
    the model never saw gets a world of its own."""
    import numpy as np

    from pipeline.dataset import read_manifest
    from pipeline.dynamics.closed_loop import surface_worlds
    from pipeline.dynamics.data import sample_windows
    from pipeline.dynamics.train import fit_worlds

    tr, val = episodes
    man = read_manifest(dataset).set_index("episode_id")
    surfaces = [man.loc[i, "surface"] for i in tr.ids]
    model = DynamicsModel(ModelConfig(h=20, hidden=16, fc=(16,), dropout=0.0, graph=PHYSICS_GRAPH,
                                      worlds=tuple(tr.ids), surfaces=tuple(surfaces)), norm)
    opt = torch.optim.Adam([{"params": [q for n, q in model.named_parameters() if not n.startswith("physics.")]},
                            {"params": model.physics.parameters(), "lr": 3e-2}], lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    with torch.enable_grad():
        for _ in range(150):
            obs, u, valid, e = sample_windows(tr, 64, 20, 4, gen, True)
            loss = rollout_loss(model, obs, u, valid, world=model.physics.worlds(e))
            opt.zero_grad()
            loss.backward()
            opt.step()
    mu = model.physics.worlds().mean(1)
    low = surfaces.index("low")
    assert all(float(mu[i]) > float(mu[low]) for i, s in enumerate(surfaces) if s == "high")
    with surface_worlds(model, "high"):
        drawn = model.physics.draw(32, torch.Generator().manual_seed(1), torch.device("cpu"))
    highs = model.physics.worlds(torch.tensor([i for i, s in enumerate(surfaces) if s == "high"]))
    assert all(any(torch.allclose(d, h_) for h_ in highs) for d in drawn)
    assert model.physics.pool is None  # every world again after the block
    own = fit_worlds(model, val, steps=30)
    start = model.physics.w0 * model.physics.world.detach().mean(0).exp()
    assert own.shape == (1, 2) and np.isfinite(own.numpy()).all() and not torch.allclose(own[0], start, atol=1e-3)
    assert all(q.requires_grad for q in model.parameters())  # the fit froze the model only while it ran


def test_the_stage_trains_validates_and_saves_a_physics_graph(dataset, episodes, mlflow_home, tmp_path):
    """``dynamics.graph: physics`` through the ``train_dynamics`` stage (real MLflow, the small dataset): the
    validation replays each validation run in a world fitted to it, the closed loop runs on the split-friction
    validation run (no training run on that surface: every world), and the saved model loads with its worlds."""
    import json

    import yaml

    from pipeline.stages import train_dynamics

    params = {"dynamics": {"graph": "physics", "hidden": 16, "fc": [16], "epochs": 2, "m": 3, "eval_every": 1,
                           "baselines": False, "plots": 1, "threads": 1, "device": "cpu", "sensor_lag": True}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    out, metrics_path = tmp_path / "dynamics", tmp_path / "metrics.json"
    results = train_dynamics.run(tmp_path / "params.yaml", dataset, out, metrics_path)
    assert set(results) == {"causal_gru"} and results["causal_gru"]["normalised_rmse@full"] > 0
    assert {k.split(".")[1] for k in results["causal_gru"] if k.startswith("closed_loop.")} == {"split"}
    back = checkpoint.load(out)
    assert back.cfg.physics and back.cfg.worlds == tuple(episodes[0].ids) and back.cfg.sensor_lag
    assert float(back.physics.lags().min()) > 0.0 and float(back.physics.lags().max()) < 1.0  # fitted, in range
    from pipeline.dataset import read_manifest
    man = read_manifest(dataset).set_index("episode_id")
    assert back.cfg.surfaces == tuple(man.loc[i, "surface"] for i in back.cfg.worlds)  # per-surface draws
    assert "causal_gru.closed_loop.split.stop_s_model" in json.loads(metrics_path.read_text())
    with pytest.raises(ValueError, match="dynamics.graph = 'newton': must be one of gru, physics"):
        params["dynamics"]["graph"] = "newton"
        (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
        train_dynamics.run(tmp_path / "params.yaml", dataset, out, metrics_path)
