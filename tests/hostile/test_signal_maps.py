"""Hostile signal maps: YAML syntax errors, maps that are a list, a single value or empty, entries of the wrong type,
and units that disagree with the DBC's (``mph`` or ``bar`` where the DBC scales km/h or MPa) are each one line
naming the map (and line); a unit the DBC confirms is converted, one it cannot confirm is warned about."""

from __future__ import annotations

import warnings

import pytest
import yaml

from pipeline.canbus.dbc import load_dbc
from pipeline.canbus.signalmap import UnitWarning, load_signal_map
from pipeline.cli import main
from tests.conftest import DBC, SIGNALS

KNOWN = "dbc, vehicle, vehicle_params, channels, integrity, messages"

# a US-style DBC with units in several spellings, and none or an unknown one on some signals
US_DBC = """VERSION ""
NS_ :
BS_:
BU_: ECU
BO_ 256 SPEEDS: 8 ECU
 SG_ VehSpd : 0|16@1+ (0.01,0) [0|655.35] "mph" ECU
 SG_ WhlSpdFL : 16|16@1+ (0.01,0) [0|655.35] "Unit_KiloMeterPerHour" ECU
 SG_ WhlSpdFR : 32|16@1+ (0.01,0) [0|655.35] "" ECU
 SG_ WhlSpdRL : 48|16@1+ (0.01,0) [0|655.35] "furlong/fortnight" ECU
BO_ 257 BRAKE: 8 ECU
 SG_ PedalForce : 0|16@1+ (0.1,0) [0|2000] "N" ECU
 SG_ Press_FL : 16|16@1+ (0.01,0) [0|300] "bar" ECU
 SG_ Press_FR : 32|16@1+ (0.1,0) [0|3000] "psi" ECU
 SG_ Accel : 48|16@1- (0.001,0) [-4|4] "g" ECU
"""
US_MAP = {"dbc": "us.dbc", "vehicle": "us_car", "channels": {
    "v": {"message": "SPEEDS", "signal": "VehSpd", "unit": "mph"},
    "w_fl": {"message": "SPEEDS", "signal": "WhlSpdFL", "unit": "kph"},
    "w_fr": {"message": "SPEEDS", "signal": "WhlSpdFR", "unit": "km/h"},
    "w_rl": {"message": "SPEEDS", "signal": "WhlSpdRL", "unit": "km/h"},
    "f_brake": {"message": "BRAKE", "signal": "PedalForce", "unit": "N"},
    "p_fl": {"message": "BRAKE", "signal": "Press_FL", "unit": "bar"},
    "p_fr": {"message": "BRAKE", "signal": "Press_FR", "unit": "psi"},
    "ax": {"message": "BRAKE", "signal": "Accel", "unit": "g"}}}


@pytest.fixture
def us_car(tmp_path):
    """The US-style DBC beside its map; returns (the DBC, a writer of a map edited by ``{channel: unit}``)."""
    (tmp_path / "us.dbc").write_text(US_DBC)

    def write(units: dict[str, str] | None = None, name: str = "us.yaml"):
        doc = yaml.safe_load(yaml.safe_dump(US_MAP))
        for ch, unit in (units or {}).items():
            doc["channels"][ch]["unit"] = unit
        path = tmp_path / name
        path.write_text(yaml.safe_dump(doc))
        return path
    return load_dbc(tmp_path / "us.dbc"), write


def test_a_unit_the_dbc_confirms_is_converted_and_one_it_cannot_is_warned_about(us_car):
    db, write = us_car
    path = write()
    smap = load_signal_map(path)
    with pytest.warns(UnitWarning) as seen:
        notes = smap.validate(db)
    assert [str(w.message) for w in seen] == [
        f"signal map {path}: units taken on trust for w_fr (SPEEDS.WhlSpdFR: no unit in the DBC), w_rl "
        "(SPEEDS.WhlSpdRL: DBC unit 'furlong/fortnight' not known here)"]
    assert notes == ["w_fr (SPEEDS.WhlSpdFR: no unit in the DBC)",
                     "w_rl (SPEEDS.WhlSpdRL: DBC unit 'furlong/fortnight' not known here)"]
    speeds = db.get_message_by_name("SPEEDS")
    frame = speeds.decode(speeds.encode({"VehSpd": 62.14, "WhlSpdFL": 100.0, "WhlSpdFR": 0, "WhlSpdRL": 0}))
    assert smap.channels["v"].to_channel(frame["VehSpd"]) == pytest.approx(100.0, abs=0.01)  # mph -> km/h
    assert smap.channels["w_fl"].to_channel(frame["WhlSpdFL"]) == pytest.approx(100.0)  # kph is km/h
    brake = db.get_message_by_name("BRAKE")
    frame = brake.decode(brake.encode({"PedalForce": 300, "Press_FL": 120.0, "Press_FR": 1450.4, "Accel": -0.8}))
    assert smap.channels["p_fl"].to_channel(frame["Press_FL"]) == pytest.approx(12.0)  # bar -> MPa
    assert smap.channels["p_fr"].to_channel(frame["Press_FR"]) == pytest.approx(10.0, abs=1e-3)  # psi -> MPa
    assert smap.channels["ax"].to_channel(frame["Accel"]) == pytest.approx(-0.8 * 9.80665)  # g -> m/s^2


@pytest.mark.parametrize("channel,unit,signal,dbc_unit,fix", [
    ("v", "km/h", "SPEEDS.VehSpd", "mph", "mph"),  # the DBC is in mph: km/h would be 1.6 times too slow
    ("w_fl", "mph", "SPEEDS.WhlSpdFL", "Unit_KiloMeterPerHour", "km/h"),
    ("p_fl", "MPa", "BRAKE.Press_FL", "bar", "bar"),
    ("p_fr", "bar", "BRAKE.Press_FR", "psi", "psi"),
    ("ax", "m/s^2", "BRAKE.Accel", "g", "g"),
])
def test_a_map_unit_that_disagrees_with_the_dbc_names_both_in_one_line(us_car, channel, unit, signal, dbc_unit,
                                                                       fix):
    db, write = us_car
    path = write({channel: unit}, f"{channel}.yaml")
    contract = {"v": "km/h", "w_fl": "km/h", "p_fl": "MPa", "p_fr": "MPa", "ax": "m/s^2"}[channel]
    with pytest.raises(ValueError) as err, warnings.catch_warnings():
        warnings.simplefilter("ignore", UnitWarning)
        load_signal_map(path).validate(db)
    assert str(err.value) == (
        f"signal map {path} does not fit the DBC: {channel}: the map says unit: {unit} but the DBC scales {signal} "
        f"in {dbc_unit!r}; a map's unit is the signal's as the DBC scales it (converted to the contract's "
        f"{contract}): set unit: {fix}")


@pytest.mark.parametrize("channel,old,new,signal,dbc_unit", [
    ("v", "signal: GndSpd,        unit: km/h", "signal: GndSpd,        unit: mph", "GROUND_SPEED.GndSpd", "km/h"),
    ("p_fl", "signal: WhlPress_FL,   unit: MPa", "signal: WhlPress_FL,   unit: bar", "BRAKE_PRESSURE.WhlPress_FL",
     "MPa"),
])
def test_the_project_map_with_mph_or_bar_is_refused_by_decode_and_nothing_is_written(tmp_path, capsys, channel, old,
                                                                                     new, signal, dbc_unit):
    """The issue's case: `unit: mph` on the test car's km/h speed (or bar on its MPa pressure) was decoded
    silently, 1.6 (or 10) times off; now decode stops before reading a log."""
    text = SIGNALS.read_text().replace("dbc: reinvbc_testcar.dbc", f"dbc: {DBC}")
    assert old in text
    path = tmp_path / f"{channel}_signals.yaml"
    path.write_text(text.replace(old, new))
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "run.asc").write_text("date Mon Jun 1 09:00:00 2026\n")
    out = tmp_path / "decoded"
    assert main(["decode", str(logs), "--out", str(out), "--signals", str(path), "--no-track"]) == 2
    unit = new.split()[-1]
    assert capsys.readouterr().err == (
        f"reinvbc decode: error: signal map {path} does not fit the DBC: {channel}: the map says unit: {unit} but "
        f"the DBC scales {signal} in {dbc_unit!r}; a map's unit is the signal's as the DBC scales it (converted to "
        f"the contract's {dbc_unit}): set unit: {dbc_unit}\n")
    assert not out.exists() and sorted(p.name for p in logs.iterdir()) == ["run.asc"]


GOOD_V = "{message: GROUND_SPEED, signal: GndSpd, unit: km/h}"


@pytest.mark.parametrize("text,where,problem", [
    (f"dbc: x.dbc\nchannels:\n  v: {GOOD_V[:-1]}\n", ":4:1",
     "expected ',' or '}', but got '<stream end>' (while parsing a flow mapping at line 3, column 6)"),
    (f"dbc: x.dbc\nchannels:\n  v: {GOOD_V}\n  v: {GOOD_V}\n", ":4:3", "key 'v' given twice (first on line 3)"),
    (f"dbc: x.dbc\nchannels:\n\tv: {GOOD_V}\n", ":3:1", "found character '\\t' that cannot start any token"),
    (f"dbc: x.dbc\nchannels:\n  v: {GOOD_V}\n w_fl: {GOOD_V}\n", ":4:2",
     "expected <block end>, but found '<block mapping start>' (while parsing a block mapping at line 1, column 1)"),
])
def test_a_yaml_syntax_error_names_the_map_line_and_column(tmp_path, text, where, problem):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_signal_map(path)
    assert str(err.value) == f"{path}{where}: not valid YAML: {problem}"


@pytest.mark.parametrize("text,line", [
    ("", f"a signal map is a mapping with {KNOWN}; it is empty"),  # was a TypeError about NoneType
    ("# only a comment\n", f"a signal map is a mapping with {KNOWN}; it is empty"),
    ("{}\n", f"a signal map is a mapping with {KNOWN}; it is empty"),
    ("- v\n- w_fl\n", f"a signal map is a mapping with {KNOWN}; not a list"),
    ("data/dbc/reinvbc_testcar.dbc\n", f"a signal map is a mapping with {KNOWN}; not a single value"),
    ("dbc: x.dbc\nchannels: [v, w_fl]\n", "channels = ['v', 'w_fl']: must be a mapping of NAME: {...} entries"),
    ("dbc: [x.dbc]\n", "dbc = ['x.dbc']: must be a string"),
    ("dbc: x.dbc\nintegrity: GROUND_SPEED\n", "integrity = 'GROUND_SPEED': must be a mapping of NAME: {...} entries"),
    ("dbc: x.dbc\nchannels:\n  v: GndSpd\n", "channel 'v' = 'GndSpd': must be a mapping with message, signal, unit"),
    ("dbc: x.dbc\nchannels:\n  v: {message: M, signal: S, unit: km/h, factor: fast}\n",
     "channels.v.factor = 'fast': must be a number"),
    ("dbc: x.dbc\nchannels:\n  v: {message: M, signal: S, unit: km/h, invert: maybe}\n",
     "channels.v.invert = 'maybe': must be true or false"),
    ("dbc: x.dbc\nchannels:\n  v: {message: M, signal: S, unit: 3.6}\n", "channels.v.unit = 3.6: must be a string"),
    ("dbc: x.dbc\nchannels:\n  yaw_rate: {message: M, signal: S, unit: rad/s, sign: {signal: D, negative_when: 2}}\n",
     "channels.yaw_rate.sign.negative_when = 2: must be an integer in [0, 1]"),
    ("dbc: x.dbc\nchannels:\n  yaw_rate: {message: M, signal: S, unit: rad/s, sign: D}\n",
     "channel 'yaw_rate': sign = 'D': must be a mapping with signal (and negative_when: 0 or 1)"),
    ("dbc: x.dbc\nchannels:\n  v: {message: M, signal: S, unit: bar}\n",
     "channel v: no conversion from 'bar' to 'km/h'; known: ['km/h', 'm/s', 'mph']"),
    ("dbc: x.dbc\nchannels:\n  p_fl: {message: M, signal: S, unit: mph}\n",
     "channel p_fl: no conversion from 'mph' to 'MPa'; known: ['MPa', 'Pa', 'bar', 'kPa', 'psi']"),
    ("dbc: x.dbc\nintegrity:\n  M: [counter, checksum]\n",
     "integrity M = ['counter', 'checksum']: must be a mapping with add_id, add_length, algorithm, checksum, "
     "counter, counter_modulo, data_id"),
    ("dbc: x.dbc\nintegrity:\n  M: {checksum: C, data_id: abc}\n",
     "integrity.M.data_id = 'abc': must be an integer or a list of integers or null"),
])
def test_a_map_of_the_wrong_shape_or_type_is_one_line_naming_the_file(tmp_path, text, line):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_signal_map(path)
    assert str(err.value) == f"{path}: {line}"


def test_an_empty_or_dbc_less_map_stops_decode_with_one_line_and_loses_nothing(tmp_path, capsys):
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "run.asc").write_text("date Mon Jun 1 09:00:00 2026\n")
    empty, no_dbc = tmp_path / "empty.yaml", tmp_path / "no_dbc.yaml"
    empty.write_text("")
    no_dbc.write_text(f"channels:\n  v: {GOOD_V}\n  f_brake: {{message: DRIVER_PEDALS, signal: BrkPedalForce, "
                      "unit: N}\n")
    out = tmp_path / "decoded"
    for path, line in ((empty, f"{empty}: a signal map is a mapping with {KNOWN}; it is empty"),
                       (no_dbc, f"signal map {no_dbc} names no DBC: add dbc: FILE (relative to the map's folder) "
                                "or pass --dbc PATH")):
        assert main(["decode", str(logs), "--out", str(out), "--signals", str(path), "--no-track"]) == 2
        assert capsys.readouterr().err == f"reinvbc decode: error: {line}\n"
    assert not out.exists() and sorted(p.name for p in logs.iterdir()) == ["run.asc"]


def test_a_non_utf8_map_names_the_file_and_line(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_bytes(b"dbc: x.dbc\nvehicle: B\xe9tonni\xe8re\n")
    with pytest.raises(ValueError) as err:
        load_signal_map(path)
    assert str(err.value) == f"{path}:2: not UTF-8 text (byte 21); a signal map is UTF-8 YAML"


def test_a_zero_factor_is_refused(tmp_path):
    """``factor: 0`` would decode a channel that is always 0 (and divide by zero in the encoder): refused."""
    doc = yaml.safe_load(SIGNALS.read_text())
    doc["dbc"] = str(DBC)
    doc["channels"]["v"]["factor"] = 0
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError) as err:
        load_signal_map(path)
    assert str(err.value) == f"{path}: channels.v.factor = 0: must be a non-zero number (0 makes the channel 0)"
