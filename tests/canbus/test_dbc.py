import numpy as np
import pytest

from pipeline.canbus.dbc import cycle_time_s, load_dbc
from pipeline.canbus.e2e import checksum_byte
from pipeline.sim.sensors import SENSOR_SPEC
from tests.conftest import DBC


def test_project_dbc_is_a_production_style_chassis_bus(testcar):
    db, smap = testcar
    assert len(db.messages) >= 9
    periods = {m.name: cycle_time_s(m) for m in db.messages}
    assert periods["WHEEL_SPEED_FRONT"] == 0.01 and periods["IMU_RATES"] == 0.01
    assert periods["HCU_VALVE_CMD"] == 0.02 and periods["DRIVER_PEDALS"] == 0.02
    signals = [s for m in db.messages for s in m.signals]
    assert any(s.byte_order == "big_endian" for s in signals)
    assert any(s.is_signed for s in signals)
    assert any(m.is_multiplexed() for m in db.messages)
    cmd = db.get_message_by_name("HCU_VALVE_CMD")
    assert cmd.get_signal_by_name("ValveCmd_FL").length == 2
    assert cmd.get_signal_by_name("ValveCmd_FL").choices[2] == "decrease"
    for name, it in smap.integrity.items():  # every safety message: counter + byte-aligned checksum
        msg = db.get_message_by_name(name)
        assert msg.get_signal_by_name(it.counter).length == 4
        assert 0 <= checksum_byte(msg.get_signal_by_name(it.checksum)) < msg.length


def test_every_signal_round_trips_through_cantools(testcar):
    db, _ = testcar
    rng = np.random.default_rng(0)
    for msg in db.messages:
        pages = [None]
        if msg.is_multiplexed():
            pages = [0, 1]
        for page in pages:
            for _ in range(20):
                values = {}
                for s in msg.signals:
                    if s.multiplexer_ids is not None and page not in s.multiplexer_ids:
                        continue
                    if s.is_multiplexer:
                        values[s.name] = page
                        continue
                    raw = int(rng.integers(s.minimum / s.scale - s.offset / s.scale if s.minimum is not None else 0,
                                           s.maximum / s.scale - s.offset / s.scale + 1))
                    values[s.name] = raw * s.scale + s.offset
                back = db.decode_message(msg.frame_id, msg.encode(values), decode_choices=False)
                for k, v in values.items():
                    assert back[k] == pytest.approx(v, abs=1e-9 + abs(msg.get_signal_by_name(k).scale) / 2), k


def test_sensor_resolutions_equal_the_dbc_scaling(testcar):
    db, smap = testcar
    for ch, (_, _, resolution, _) in SENSOR_SPEC.items():
        src = smap.channels[ch]
        sig = db.get_message_by_name(src.message).get_signal_by_name(src.signal)
        assert sig.scale * src.scale == pytest.approx(resolution), ch


def test_bad_dbc_input_gives_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="DBC file not found"):
        load_dbc(tmp_path / "missing.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc\n SG_ ???")
    with pytest.raises(ValueError, match="cannot parse DBC"):
        load_dbc(bad)
    assert load_dbc(DBC).get_message_by_frame_id(0xA0).name == "WHEEL_SPEED_FRONT"


def test_the_shared_production_dbcs_load_non_strict(fixtures_dir):
    vw = load_dbc(fixtures_dir / "dbc" / "vw_mqb.dbc")
    assert vw.get_message_by_name("ESP_19").frame_id == 0xB2
    assert load_dbc(fixtures_dir / "dbc" / "abs.dbc").get_message_by_name("BREMSE_33")
