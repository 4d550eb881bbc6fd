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


def _world(mu=(1.0, 1.0), n=1, shape=(25.0, 0.4)):
    """World rows (``worlds.py``): the levels, then one tyre shape on both sides."""
    a, b = shape
    return torch.tensor([[*mu, a, a, b, b]] * n)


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
    rows = {tuple(round(float(x), 3) for x in d[:2]) for d in drawn}
    assert rows == {(1.0, 1.0), (0.4, 0.4), (1.0, 0.4)}  # each draw one whole world, every one drawn, no blend
    ph.use_worlds(torch.tensor([1]))
    assert torch.allclose(ph.draw(8, gen, torch.device("cpu"))[:, :2], torch.tensor(0.4))
    ph.use_worlds(None)
    mean = ph.draw(2, None, torch.device("cpu"))  # no generator: the pool's mean (open-loop replay)
    assert float(mean[0, 0]) == pytest.approx((1.0 + 0.4 + 1.0) / 3)


def test_surface_worlds_are_one_road_per_label_and_each_run_stays_near_its_road(no_grad):
    """``worlds: surface``: runs with one surface label share the tyre's shape and their levels lie within the
    spread of their surface's, whatever the fit does to their own parameters; different labels, and a run without
    one, are roads of their own (the unlabelled ones one shape among them); a run the model never saw starts on its
    road and keeps its shape."""
    from pipeline.dynamics.worlds import WorldTable

    labels = ("high", "low", "high", "", "low", "")
    tab = WorldTable(6, "surface", labels, spread=0.1)
    tab.world.copy_(torch.tensor([[9.0, -9.0], [0.3, 0.0], [-9.0, 9.0], [2.0, 2.0], [0.0, 0.0], [-2.0, -2.0]]))
    tab.group_world.copy_(torch.tensor([[0.4, 0.4], [-0.6, -0.6], [0.0, 0.0], [0.1, 0.1]]))
    tab.group_shape.copy_(torch.randn(3, 2, 2, generator=torch.Generator().manual_seed(0)) * 0.3)
    w = tab.worlds()
    assert w.shape == (6, 6)
    assert torch.equal(w[0, 2:], w[2, 2:]) and torch.equal(w[1, 2:], w[4, 2:])  # one curve per road
    assert not torch.allclose(w[0, 2:], w[1, 2:]) and not torch.allclose(w[0, 2:], w[3, 2:])
    assert torch.equal(w[3, 2:], w[5, 2:]) and not torch.allclose(w[3, :2], w[5, :2])  # unlabelled: own levels
    assert not hasattr(tab, "shape")  # the shared shape is the run mode's only
    road = 0.8 * torch.exp(torch.tensor(0.4))
    assert ((w[[0, 2], :2] / road).log().abs() <= 0.1 + 1e-6).all()  # +-10 % even for a runaway parameter
    assert float(w[0, 0]) > float(road) > float(w[0, 1])
    start = tab.start_for(["low", "wet_moon", ""])
    assert torch.allclose(start[0], tab._rows(torch.tensor([1]), torch.zeros(1, 2))[0])  # its road, no deviation
    assert torch.allclose(start[1], w.mean(0)) and torch.allclose(start[2], w.mean(0))  # unknown: the mean
    moved = tab.relevel(start, torch.full((3, 2), 5.0), torch.tensor([True, False, False]))
    assert float(moved[0, 0] / start[0, 0]) == pytest.approx(float(torch.exp(torch.tensor(0.1))), rel=1e-4)
    assert float(moved[1, 0] / start[1, 0]) == pytest.approx(float(torch.exp(torch.tensor(4.0))), rel=1e-4)
    assert torch.equal(moved[:, 2:], start[:, 2:])
    drawn = tab.draw(32, torch.Generator().manual_seed(0), torch.device("cpu"))
    assert all(any(torch.equal(d, r) for r in w) for d in drawn)  # whole recorded worlds, no blend
    run = WorldTable(2, "run")
    assert torch.equal(run.worlds()[:, 2:], torch.tensor([[25.0, 25.0, 0.4, 0.4]] * 2))  # one shape for all
    with pytest.raises(ValueError, match="unknown worlds mode 'lane'; known: run, surface"):
        WorldTable(2, "lane")
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a", "b"), surfaces=("high", "high"),
                      world_mode="surface", world_spread=0.05)
    back = ModelConfig.from_json(cfg.to_json())
    assert (back.world_mode, back.world_spread) == ("surface", 0.05)
    assert DynamicsModel(back).physics.group_world.shape == (1, 2)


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


@pytest.mark.parametrize("mode", ["run", "surface"])
def test_the_fit_tells_the_surfaces_apart_and_each_surface_draws_its_own_worlds(dataset, episodes, norm, seeded, mode,
                                                                                tmp_path):
    """Fitted on the small dataset (asphalt rule, asphalt random, wet-basalt random), both asphalt runs' worlds
    carry more friction than the basalt run's; a surface's closed loop draws only its own runs' worlds, and a run
    the model never saw gets a world of its own. With ``surface`` worlds both asphalt runs are one curve, and the
    fitted model saves and loads with its roads."""
    import numpy as np

    from pipeline.dataset import read_manifest
    from pipeline.dynamics.closed_loop import surface_worlds
    from pipeline.dynamics.data import sample_windows
    from pipeline.dynamics.train import fit_worlds

    tr, val = episodes
    man = read_manifest(dataset).set_index("episode_id")
    surfaces = [man.loc[i, "surface"] for i in tr.ids]
    model = DynamicsModel(ModelConfig(h=20, hidden=16, fc=(16,), dropout=0.0, graph=PHYSICS_GRAPH,
                                      worlds=tuple(tr.ids), surfaces=tuple(surfaces), world_mode=mode), norm)
    opt = torch.optim.Adam([{"params": [q for n, q in model.named_parameters() if not n.startswith("physics.")]},
                            {"params": model.physics.parameters(), "lr": 3e-2}], lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    with torch.enable_grad():
        for _ in range(150):
            obs, u, valid, e, _ = sample_windows(tr, 64, 20, 4, gen, True)
            loss = rollout_loss(model, obs, u, valid, world=model.physics.worlds(e))
            opt.zero_grad()
            loss.backward()
            opt.step()
    mu = model.physics.worlds()[:, :2].detach().mean(1)
    low = surfaces.index("low")
    assert all(float(mu[i]) > float(mu[low]) for i, s in enumerate(surfaces) if s == "high")
    with surface_worlds(model, "high"):
        drawn = model.physics.draw(32, torch.Generator().manual_seed(1), torch.device("cpu"))
    highs = model.physics.worlds(torch.tensor([i for i, s in enumerate(surfaces) if s == "high"]))
    assert all(any(torch.allclose(d, h_) for h_ in highs) for d in drawn)
    assert model.physics.pool is None  # every world again after the block
    if mode == "surface":
        a, b = (model.physics.worlds(torch.tensor([i])).detach() for i, s in enumerate(surfaces) if s == "high")
        assert torch.equal(a[0, 2:], b[0, 2:]) and float((a[0, 0] / b[0, 0]).log().abs()) <= 0.2 + 1e-6
        checkpoint.save(model, tmp_path / "m")
        back = checkpoint.load(tmp_path / "m")
        assert back.physics.mode == "surface" and torch.equal(back.physics.worlds(), model.physics.worlds())
    with pytest.raises(ValueError, match="2 surface labels for 1 episodes"):
        fit_worlds(model, val, steps=1, surfaces=["split", "high"])
    own = fit_worlds(model, val, steps=30, surfaces=[man.loc[val.ids[0], "surface"]])
    start = model.physics.worlds().detach().mean(0)  # split friction: no training run of it, the mean world
    assert own.shape == (1, 6) and np.isfinite(own.numpy()).all() and not torch.allclose(own[0], start, atol=1e-3)
    assert torch.equal(own[0, 2:], start[2:])  # the fit moves the level only, the shape is the model's
    assert all(q.requires_grad for q in model.parameters())  # the fit froze the model only while it ran


def test_the_stage_trains_validates_and_saves_a_physics_graph(dataset, episodes, mlflow_home, tmp_path):
    """``dynamics.graph: physics`` through the ``train_dynamics`` stage (real MLflow, the small dataset): the
    validation replays each validation run in a world fitted to it, the closed loop runs on the split-friction
    validation run (no training run on that surface: every world), the paper's GRU graph is trained and checked
    beside it, and the saved model loads with its worlds (one per recorded surface)."""
    import json

    import yaml

    from pipeline.stages import train_dynamics

    params = {"dynamics": {"graph": "physics", "hidden": 16, "fc": [16], "epochs": 2, "m": 3, "eval_every": 1,
                           "baselines": True, "ensemble_members": 2, "ensemble_epochs": 1, "plots": 1,
                           "threads": 1, "device": "cpu", "sensor_lag": True, "worlds": "surface",
                           "select": "closed_loop"}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    out, metrics_path = tmp_path / "dynamics", tmp_path / "metrics.json"
    results = train_dynamics.run(tmp_path / "params.yaml", dataset, out, metrics_path)
    assert set(results) == {"causal_gru", "paper_gru", "gru_one_step", "mlp_ensemble"}
    assert results["causal_gru"]["normalised_rmse@full"] > 0
    for name in ("causal_gru", "paper_gru"):
        assert {k.split(".")[1] for k in results[name] if k.startswith("closed_loop.")} == {"split"}
    table = (out / "validation.md").read_text()
    assert "| metric | causal_gru | paper_gru (paper's graph) | gru_one_step | mlp_ensemble |" in table
    assert "| split | causal_gru |" in table and "| split | paper_gru (paper's graph) |" in table
    back = checkpoint.load(out)
    assert back.cfg.physics and back.cfg.worlds == tuple(episodes[0].ids) and back.cfg.sensor_lag
    assert back.physics.mode == "surface" and back.physics.group_world.shape == (2, 2)  # high, low
    lags = back.physics.lags().detach()
    assert float(lags.min()) > 0.0 and float(lags.max()) < 1.0  # fitted, in range
    from pipeline.dataset import read_manifest
    man = read_manifest(dataset).set_index("episode_id")
    assert back.cfg.surfaces == tuple(man.loc[i, "surface"] for i in back.cfg.worlds)  # per-surface draws
    assert "causal_gru.closed_loop.split.ax_model" in json.loads(metrics_path.read_text())
    # the closed loop against the recording (the rule's split-friction run): split has no training world, so the
    # check is reported (marked) but cannot pick the model, which is then the best open loop
    for name in ("causal_gru", "paper_gru"):
        check = {k: v for k, v in results[name].items()
                 if k.startswith("closed_loop_check.") and k != "closed_loop_check.error"}
        assert set(check) == {f"closed_loop_check.rule.split.{k}" for k in (
            "distance_ratio", "lock_model", "lock_recorded", "lock_disagreement", "known_surface")}
        assert check["closed_loop_check.rule.split.known_surface"] == (0.0 if name == "causal_gru" else 1.0)
    assert 0.2 < results["causal_gru"]["closed_loop_check.rule.split.distance_ratio"] < 5.0
    assert "closed_loop_check.error" in results["paper_gru"]  # a GRU draws no worlds: its check counts
    history = json.loads((out / "config.json").read_text())["history"]
    vals = [r for r in history if "val_rollout_error" in r]
    assert [r.get("kept") for r in vals].count(1.0) == 1 and "val_closed_loop_error" not in vals[0]
    assert min(vals, key=lambda r: r["val_rollout_error"]).get("kept") == 1.0
    assert "| rule | split * | causal_gru |" in table and "| rule | split | paper_gru (paper's graph) |" in table
    assert json.loads(metrics_path.read_text())["paper_gru.normalised_rmse@full"] > 0
    with pytest.raises(ValueError, match="dynamics.graph = 'newton': must be one of gru, physics"):
        params["dynamics"]["graph"] = "newton"
        (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
        train_dynamics.run(tmp_path / "params.yaml", dataset, out, metrics_path)
