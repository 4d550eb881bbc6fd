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
    yaw = ChannelSource("yaw_rate", "ESP_02", "ESP_Gierrate", "deg/s", sign_signal="ESP_VZ_Gierrate",
                        sign_negative_when=1)
    assert yaw.to_channel(57.29577951308232, 0) == pytest.approx(1.0)
    assert yaw.to_channel(57.29577951308232, 1) == pytest.approx(-1.0)
    value, sign = yaw.from_channel(-0.5)
    assert sign == 1 and yaw.to_channel(value, sign) == pytest.approx(-0.5)
    press = ChannelSource("p_fl", "ESP_05", "ESP_Bremsdruck", "bar")
    assert press.to_channel(120.0) == pytest.approx(12.0)
    with pytest.raises(ValueError, match="no conversion"):
        _ = ChannelSource("v", "M", "S", "rad").scale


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
