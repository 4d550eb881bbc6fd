"""The car's data sheet in the physics graph (``pipeline/dynamics/datasheet.py``, ``dynamics.car``): the gains it
gives are the car's physics (the simulated car's torque balance, resistance and load transfer), they stay as given
through training and saving, and a bad sheet is a one-line error."""

import pytest
import torch

from pipeline.config import dynamics_config, load_params
from pipeline.contract import OBS_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS, G
from pipeline.dynamics import checkpoint
from pipeline.dynamics.datasheet import KEYS, DataSheet
from pipeline.dynamics.graph import PHYSICS_GRAPH
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.physics import PREDICTS, BrakingPhysics
from pipeline.schema import ConfigError
from pipeline.sim.params import VehicleParams
from pipeline.sim.vehicle import resistance, wheel_loads

I_V, I_W, I_P = (OBS_CHANNELS.index("v"), [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS],
                 [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS])
CAR = VehicleParams()
SHEET = DataSheet.from_mapping(CAR.data_sheet())


def _known() -> dict[str, float]:
    return dict(zip(KEYS, SHEET.gains(), strict=True))


def test_the_sheets_brake_gains_hold_a_wheel_where_the_cars_caliper_torque_balances_its_tyre():
    g = _known()
    for axle, (j, kb) in enumerate(((CAR.wheel_inertia[0], CAR.brake_gain[0]), (CAR.wheel_inertia[2],
                                                                                  CAR.brake_gain[2]))):
        k, b = (g["k_front"], g["b_front"]) if axle == 0 else (g["k_rear"], g["b_rear"])
        f = 0.25  # a wheel's tyre force as a share of the car's weight
        fx = f * CAR.mass * G  # N
        # the car: J dω/dt = r Fx - k_b p = 0 at p = r Fx / k_b; the graph: dw/dt = K f - B p = 0 at p = K f / B
        assert k * f / b == pytest.approx(CAR.rolling_radius * fx / kb, rel=1e-9)
        # and a wheel's spin-up per unit force is r² m g / J, whatever the pressure
        assert k == pytest.approx(CAR.rolling_radius ** 2 * CAR.mass * G / j, rel=1e-9)


def test_the_sheets_load_transfer_is_the_cars_static_axle_load_and_its_shift_under_braking():
    fz = torch.zeros(4).numpy()
    for ax in (0.0, -6.0):  # m/s²: standing, braking at 0.6 g
        wheel_loads(CAR.static_loads, CAR.mass, CAR.cg_height, CAR.wheelbase_m, CAR.track, CAR.front_roll_share,
                    ax, 0.0, fz)
        share = (fz[0] + fz[1]) / fz.sum()
        assert share == pytest.approx(_known()["front_share"] + _known()["transfer"] * (-ax / G), abs=1e-9)


def test_a_coupled_graph_built_on_the_sheet_rolls_with_released_brakes_at_the_cars_own_resistance():
    """Uncoupled, the body takes the tyre force before the wheels' implicit step, ``1 + dt * stiffness`` times the
    force that turns the wheels down with the car: 0.107 m/s² at 20 km/h where the car rolls at 0.128."""
    ph = BrakingPhysics(worlds=1, known=SHEET.gains(), coupled=True)
    with torch.no_grad():
        for v_kmh in (20.0, 40.0, 80.0):
            obs = torch.zeros(1, len(OBS_CHANNELS))
            obs[:, I_V], obs[:, I_W] = v_kmh, v_kmh
            for _ in range(10):  # 0.2 s: past the wheels' start at the car's speed, they trail it by their inertia
                out, _ = ph(obs, obs.clone(), torch.tensor([[1.0, 1.0, 25.0, 25.0, 0.4, 0.4]]))
                obs = obs.clone()
                obs[:, I_W], obs[:, I_V] = out[:, :4], out[:, PREDICTS.index("v")]
            v = float(obs[0, I_V]) / 3.6
            car = resistance(v, CAR.drag_area, CAR.rolling_resistance, CAR.mass) / CAR.mass  # m/s²
            assert float(out[0, PREDICTS.index("ax")]) == pytest.approx(-car, abs=0.01)


def test_the_known_gains_are_not_fitted_and_survive_saving_while_the_rest_learns(tmp_path):
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=("a",), known=SHEET.gains())
    model = DynamicsModel(cfg)
    ph = model.physics
    before = {n: p.detach().clone() for n, p in ph.named_parameters()}
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=0.1)
    obs = torch.zeros(2, len(OBS_CHANNELS))
    obs[:, I_V], obs[:, I_W], obs[:, I_P] = 40.0, torch.tensor([[36.0] * 4, [30.0] * 4]), 6.0
    pred, _ = ph(obs, obs.clone(), ph.worlds(torch.tensor([0, 0])))
    pred.pow(2).sum().backward()
    opt.step()
    moved = {n for n, p in ph.named_parameters() if not torch.equal(p, before[n])}
    assert moved and not moved & {"log_k", "log_b", "log_c", "psi_raw"}
    checkpoint.save(model, tmp_path / "m")
    back = checkpoint.load(tmp_path / "m")
    assert back.cfg.known == pytest.approx(SHEET.gains())
    assert torch.allclose(back.physics.k0, torch.tensor(SHEET.gains()[:2], dtype=torch.float32))
    assert float(torch.sigmoid(back.physics.psi0[0])) == pytest.approx(_known()["front_share"], rel=1e-5)


@pytest.mark.parametrize("car, message", [
    ({"mass_kg": 1500}, "missing"),
    ({**CAR.data_sheet(), "tyre": 3}, "unknown"),
    ({**CAR.data_sheet(), "mass_kg": -1}, "mass_kg.*positive"),
    ({**CAR.data_sheet(), "drag_area_m2": -0.5}, "drag_area_m2.*positive"),
    ({**CAR.data_sheet(), "mass_kg": True}, "mass_kg.*not a number"),
    ({**CAR.data_sheet(), "wheel_inertia_kgm2": [1.0]}, "front, rear"),
    ({**CAR.data_sheet(), "cg_to_front_m": 3.0}, "between the axles"),
    ("wey", "not a mapping"),
])
def test_a_bad_data_sheet_is_a_one_line_error_naming_the_entry(car, message):
    params = load_params("params.yaml")
    params["dynamics"]["car"] = car
    with pytest.raises(ConfigError, match=message) as e:
        dynamics_config(params)
    assert "\n" not in str(e.value).strip()


def test_the_body_in_the_plane_without_a_data_sheet_is_a_one_line_error():
    params = load_params("params.yaml")
    params["dynamics"].update(graph="physics", planar=True, car=None)
    with pytest.raises(ConfigError, match="planar.*data sheet"):
        dynamics_config(params)
    params["dynamics"]["car"] = CAR.data_sheet()
    cfg = dynamics_config(params)
    assert cfg.planar and len(cfg.known_gains()) == len(KEYS)
