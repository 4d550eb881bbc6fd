import numpy as np
import pytest
import yaml

from pipeline.canbus.signalmap import ChannelSource, load_signal_map
from tests.conftest import SIGNALS


def test_project_map_covers_every_canonical_channel_and_fits_the_dbc(testcar):
    from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS

    db, smap = testcar
    assert set(smap.channels) == set(OBS_CHANNELS) | set(ACTION_CHANNELS)
    smap.validate(db)
    assert smap.dbc_path.name == "reinvbc_testcar.dbc"


def test_unit_conversion_and_a_sign_from_another_signal():
    yaw = ChannelSource("yaw_rate", "ESP_02", ("ESP_Gierrate",), "deg/s", sign_signal="ESP_VZ_Gierrate",
                        sign_negative_when=1)
    assert yaw.to_channel(57.29577951308232, 0) == pytest.approx(1.0)
    assert yaw.to_channel(57.29577951308232, 1) == pytest.approx(-1.0)
    value, sign = yaw.from_channel(-0.5)
    assert sign == 1 and yaw.to_channel(value, sign) == pytest.approx(-0.5)
    press = ChannelSource("p_fl", "ESP_05", ("ESP_Bremsdruck",), "bar")
    assert press.to_channel(120.0) == pytest.approx(12.0)
    with pytest.raises(ValueError, match="no conversion"):
        _ = ChannelSource("v", "M", ("S",), "rad").scale


def test_a_wrong_map_is_reported_whole(testcar, tmp_path):
    db, _ = testcar
    doc = yaml.safe_load(SIGNALS.read_text())
    doc["channels"]["v"]["message"] = "NO_SUCH_MESSAGE"
    doc["channels"]["w_fl"]["signal"] = "NoSuchSignal"
    doc["integrity"]["IMU_RATES"]["algorithm"] = "md5"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError) as err:
        load_signal_map(path).validate(db)
    text = str(err.value)
    assert "NO_SUCH_MESSAGE" in text and "NoSuchSignal" in text and "md5" in text
    doc["channels"]["speed_of_light"] = {"message": "X", "signal": "Y", "unit": "km/h"}
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match="not a canonical channel"):
        load_signal_map(path)


def test_a_combined_channel_sums_coarse_and_fine_and_the_encoder_splits_it_back(toyota):
    db, smap = toyota
    src = smap.channels["steer"]
    assert src.signals == ("STEER_ANGLE", "STEER_FRACTION") and src.signal == "STEER_ANGLE+STEER_FRACTION"
    msg = db.get_message_by_name("STEER_ANGLE_SENSOR")
    steps = tuple(msg.get_signal_by_name(n).scale for n in src.signals)
    for x in np.linspace(-3.0, 3.0, 241):  # rad at the steering wheel, both signs
        y, _ = src.from_channel(x)
        parts = dict(zip(src.signals, src.split(y, steps), strict=True))
        assert parts["STEER_ANGLE"] == pytest.approx(round(parts["STEER_ANGLE"] / 1.5) * 1.5)  # whole 1.5 deg steps
        assert abs(parts["STEER_FRACTION"]) <= 0.75 + 1e-9
        dec = msg.decode(msg.encode({**parts, "STEER_RATE": 0}, strict=False), decode_choices=False)
        back = src.to_channel(dec["STEER_ANGLE"] + dec["STEER_FRACTION"])
        assert back == pytest.approx(x, abs=np.deg2rad(0.05) + 1e-9)  # half the fraction's 0.1 deg


def test_invert_flips_the_sign_and_offset_is_added_last():
    ay = ChannelSource("ay", "IMU", ("AccY",), "g", invert=True)
    assert ay.to_channel(0.5) == pytest.approx(-0.5 * 9.80665)
    assert ay.to_channel(*ay.from_channel(2.0)) == pytest.approx(2.0)
    az = ChannelSource("az", "IMU", ("AccZ",), "m/s^2", offset=-9.80665)  # a raw IMU: +g at rest
    assert az.to_channel(9.80665) == pytest.approx(0.0) and az.from_channel(0.0)[0] == pytest.approx(9.80665)
    down = ChannelSource("az", "IMU", ("AccZ",), "m/s^2", offset=-9.80665, invert=True)  # z axis pointing down
    assert down.to_channel(-9.80665) == pytest.approx(0.0)
    yaw = ChannelSource("yaw_rate", "M", ("Y",), "rad/s", sign_signal="S", invert=True)
    value, sign = yaw.from_channel(0.3)
    assert value == pytest.approx(0.3) and yaw.to_channel(value, sign) == pytest.approx(0.3)


@pytest.mark.parametrize("entry,text", [
    ({"message": "M", "signal": "A", "signals": ["A", "B"], "unit": "deg"}, "exactly one of signal"),
    ({"message": "M", "signals": "A", "unit": "deg"}, "signals must be a list"),
    ({"message": "M", "signal": "A", "unit": "deg", "offest": 1.0}, "unknown key(s) offest"),
    ({"signal": "A", "unit": "deg"}, "lacks message"),
])
def test_a_bad_channel_entry_gives_one_line_naming_it(tmp_path, entry, text):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"dbc": "x.dbc", "channels": {"steer": entry}}))
    with pytest.raises(ValueError) as err:
        load_signal_map(path)
    assert text in str(err.value) and "'steer'" in str(err.value) and "\n" not in str(err.value)


def test_integrity_options_load_and_unknown_keys_are_named(tmp_path):
    path = tmp_path / "m.yaml"
    ids = list(range(0x10, 0x20))
    path.write_text(yaml.safe_dump({"integrity": {"ESP_21": {"counter": "COUNTER", "checksum": "CHECKSUM",
                                                             "algorithm": "crc8_autosar", "data_id": ids},
                                                  "SPEED": {"checksum": "CHECKSUM", "algorithm": "sum8",
                                                            "add_length": True, "add_id": True}}}))
    smap = load_signal_map(path)
    assert smap.integrity["ESP_21"].data_id == tuple(ids) and smap.integrity["SPEED"].add_id is True
    path.write_text(yaml.safe_dump({"integrity": {"SPEED": {"checksum": "CHECKSUM", "dataid": 3}}}))
    with pytest.raises(ValueError, match=r"m.yaml: integrity SPEED: unknown key\(s\) dataid"):
        load_signal_map(path)


def test_the_dbc_is_found_relative_to_the_map_and_a_missing_one_says_where(tmp_path):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "car.dbc").write_text("VERSION \"\"\n")
    path = tmp_path / "maps" / "car.yaml"
    path.write_text(yaml.safe_dump({"dbc": "car.dbc", "channels": {}}))
    assert load_signal_map(path).dbc_path == tmp_path / "maps" / "car.dbc"
    path.write_text(yaml.safe_dump({"dbc": "../dbc/car.dbc", "channels": {}}))
    with pytest.raises(FileNotFoundError) as err:
        _ = load_signal_map(path).dbc_path
    text = str(err.value)
    assert "relative to the map's folder" in text and str((tmp_path / "maps").resolve()) in text and "--dbc" in text


def test_vehicle_params_are_part_of_the_map_and_validated(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"dbc": "x.dbc", "vehicle_params": {"steering_ratio": 13.5, "wheelbase_m": 2}}))
    assert load_signal_map(path).vehicle_params == {"steering_ratio": 13.5, "wheelbase_m": 2.0}
    path.write_text(yaml.safe_dump({"dbc": "x.dbc", "vehicle_params": {"wheelbase_m": 2.7}}))
    assert load_signal_map(path).vehicle_params == {"wheelbase_m": 2.7}  # either may be left out
    for bad, text in (({"wheelbase": 2.6}, "expected a mapping with steering_ratio, wheelbase_m"),
                      ([13.5, 2.7], "expected a mapping with steering_ratio, wheelbase_m"),
                      ({"steering_ratio": 0, "wheelbase_m": True}, "steering_ratio, wheelbase_m must be a positive")):
        path.write_text(yaml.safe_dump({"dbc": "x.dbc", "vehicle_params": bad}))
        with pytest.raises(ValueError) as err:
            load_signal_map(path)
        assert str(err.value).startswith(f"{path}: vehicle_params: {text}") and "\n" not in str(err.value)


def test_an_unknown_top_level_key_is_named_in_one_line(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"dbc": "x.dbc", "vehicle_param": {"steering_ratio": 13.5}, "chanels": {}}))
    with pytest.raises(ValueError) as err:
        load_signal_map(path)
    assert str(err.value) == (f"{path}: unknown top-level key(s) chanels, vehicle_param; known: dbc, vehicle, "
                              "vehicle_params, channels, integrity, messages")
    path.write_text("- a list, not a map\n")
    with pytest.raises(ValueError, match="a signal map is a mapping with dbc, vehicle"):
        load_signal_map(path)


def test_the_project_and_fixture_maps_still_load():
    from tests.conftest import TOYOTA_SIGNALS

    for path in (SIGNALS, TOYOTA_SIGNALS):
        smap = load_signal_map(path)
        assert smap.channels and smap.vehicle_params == {}
