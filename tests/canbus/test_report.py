"""The braking report of one log: each stop measured from its own onset, the car's geometry from the signal map,
and the figure of a map with only some valve codes."""

import numpy as np
import pytest
import yaml

from pipeline.canbus.logs import write_log
from pipeline.canbus.report import braking_report, car_geometry
from pipeline.canbus.signalmap import SignalMap, load_signal_map
from tests.canbus.drivelog import drive, stop_at, vw
from tests.conftest import SIGNALS


def _tap_then_stop(t: float) -> bool:
    # a tap of the pedal at 1.2-1.3 s, released; the real press at 1.6 s, standstill at 4.6 s
    return 1.2 <= t < 1.3 or t >= 1.6


def test_a_stop_is_measured_from_its_own_onset_not_from_a_tap_in_the_pre_roll(tmp_path):
    car = vw(tmp_path)
    log = write_log(tmp_path / "tap.blf", drive(car, 5.5, stop_at(1.6, 4.6, 40.0), _tap_then_stop, seed=2))
    rep = braking_report(log, car.db, car.smap)
    (stop,) = rep["applications"]
    assert stop["t_onset_s"] == pytest.approx(1.6, abs=0.05) and stop["v0_kmh"] == pytest.approx(40.0, abs=0.5)
    # v < 1 km/h 2.93 s after the press (3.33 s after the tap, with 4.4 m more)
    assert stop["stop_time_s"] == pytest.approx(3.0 * 39 / 40, abs=0.06)
    assert stop["distance_m"] == pytest.approx(40 / 3.6 * 3.0 / 2, abs=0.4)
    assert rep["partial_applications"] == 1  # the tap


def test_the_report_takes_the_geometry_from_the_signal_maps_field(tmp_path):
    # the field, not a second read of the map's file (there is none here)
    smap = SignalMap("my_car", None, {}, vehicle_params={"steering_ratio": 13.5})
    geo = car_geometry(smap)
    assert geo["steering_ratio"] == 13.5 and geo["source"]["steering_ratio"] == "signal map"
    assert geo["source"]["wheelbase_m"].startswith("test car") and geo["assumed"] == ["wheelbase_m"]
    assert car_geometry(smap, 15.0)["source"]["steering_ratio"] == "command line"


@pytest.fixture(scope="module")
def testcar_stop(testcar, tmp_path_factory):
    """A 40 km/h abs stop of the test car, every channel on the bus (valve codes included)."""
    from pipeline.canbus.encode import encode_run
    from pipeline.sim.controllers import make_controller
    from pipeline.sim.runner import run_episodes
    from pipeline.sim.scenarios import make_episode

    db, smap = testcar
    tr = run_episodes([make_episode("high_adhesion_straight", 40.0, seed=3, t_brake_s=0.5)], make_controller("abs"))
    msgs = encode_run(db, smap, tr.frames[0], tr.commands[0], int(tr.n_frames[0]), start_time=1.7e9)
    return write_log(tmp_path_factory.mktemp("testcar") / "stop.blf", msgs)


def test_a_map_with_only_some_valve_codes_gets_its_valve_panel(testcar, testcar_stop, tmp_path):
    db, _ = testcar
    doc = yaml.safe_load(SIGNALS.read_text())
    doc["dbc"] = str((SIGNALS.parent / doc["dbc"]).resolve())
    for c in ("u_fr", "u_rl", "u_rr"):
        del doc["channels"][c]
    (tmp_path / "u_fl.yaml").write_text(yaml.safe_dump(doc))
    smap = load_signal_map(tmp_path / "u_fl.yaml")
    rep = braking_report(testcar_stop, db, smap, plot=tmp_path / "stop.png")
    (stop,) = rep["applications"]
    assert (tmp_path / "stop.png").read_bytes()[:4] == b"\x89PNG"
    assert stop["plot_left_out"] == ["u_fr", "u_rl", "u_rr"]
    assert stop["stopped"] and np.isfinite(stop["distance_m"])
