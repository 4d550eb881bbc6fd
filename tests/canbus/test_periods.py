"""A message's period when the DBC has no GenMsgCycleTime: from the log, or the signal map's override."""

import numpy as np
import pytest

from pipeline.canbus.period import message_period
from tests.canbus.drivelog import decode_drive, drive, stop_at, toyota, vw


def _drive(car, **kw):
    # cruise at 50 km/h, brake at 10 s, standstill at 13 s: one application; every message every 24-32 ms
    return drive(car, 15.0, stop_at(10.0, 13.0, 50.0), lambda t: t >= 10.0, seed=3, **kw)


def _gaps(res):
    return [f for f in res.report.findings if f.kind.startswith("gaps")]


@pytest.mark.parametrize("make_car", [vw, lambda _: toyota()], ids=["vw_mqb", "toyota"])
def test_a_dbc_without_cycle_times_takes_each_period_from_the_log(tmp_path, make_car):
    car = make_car(tmp_path)
    assert all(not car.db.get_message_by_name(m).cycle_time for m in car.smap.messages())
    res = decode_drive(tmp_path, car, _drive(car))
    assert res.report.status == "accepted", res.report.as_dict()
    assert _gaps(res) == [] and res.dropped == [] and len(res.episodes) == 1
    periods = res.report.as_dict()["periods"]
    assert set(periods) == set(car.smap.messages()) | set(car.smap.integrity)
    for p in periods.values():
        assert p["source"] == "log" and p["period_ms"] == pytest.approx(28.0, abs=1.0)
        assert p["log_median_ms"] == p["period_ms"]


def test_the_signal_map_overrides_a_message_period(tmp_path):
    car = vw(tmp_path, extra={"messages": {"ESP_21": {"period_ms": 20}}})
    res = decode_drive(tmp_path, car, _drive(car))
    periods = res.report.as_dict()["periods"]
    assert periods["ESP_21"]["source"] == "map" and periods["ESP_21"]["period_ms"] == 20.0
    assert periods["ESP_21"]["log_median_ms"] == pytest.approx(28.0, abs=1.0)
    assert periods["ESP_19"]["source"] == "log"
    # an override far from what the log shows is warned about, with the fix
    car = vw(tmp_path, extra={"messages": {"ESP_21": {"period_ms": 10}}})
    res = decode_drive(tmp_path, car, _drive(car))
    assert any(n.startswith("ESP_21: map period 10.0 ms, but frames arrive every 2") for n in res.report.notes)


def test_a_real_dropout_is_still_a_gap(tmp_path):
    car = vw(tmp_path)
    res = decode_drive(tmp_path, car, _drive(car, dropouts={"ESP_19": (5.0, 5.5)}))
    gap, = _gaps(res)
    assert gap.where == "ESP_19" and gap.count == 1 and gap.first_time == pytest.approx(5.5, abs=0.05)
    assert res.report.as_dict()["periods"]["ESP_19"]["source"] == "log" and len(res.episodes) == 1


def test_period_sources_in_order_map_dbc_log_default(testcar, tmp_path):
    db, _ = testcar
    msg = next(m for m in db.messages if m.cycle_time)  # the test car's DBC states its periods
    every_30ms = np.arange(50) * 0.03
    p = message_period(msg, every_30ms, None, 1.0)
    assert (p.source, p.seconds) == ("dbc", msg.cycle_time / 1e3) and p.log_median_s == pytest.approx(0.03)
    assert message_period(msg, every_30ms, 25.0, 1.0).source == "map"
    esp21 = vw(tmp_path).db.get_message_by_name("ESP_21")
    jitter = np.cumsum(np.random.default_rng(0).uniform(0.024, 0.032, 200))
    jitter = np.concatenate([jitter[:100], jitter[100:] + 3.0])  # a 3 s logger pause does not count
    assert message_period(esp21, jitter, None, 1.0).seconds == pytest.approx(0.028, abs=0.001)
    few = message_period(esp21, every_30ms[:5], None, 1.0)
    assert (few.source, few.seconds) == ("default", 0.01) and "assumed 10 ms" in few.note("ESP_21")


def test_bad_period_overrides_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="messages.ESP_21 needs period_ms: a positive number"):
        vw(tmp_path, extra={"messages": {"ESP_21": {"period_ms": 0}}})
    car = vw(tmp_path, extra={"messages": {"NO_SUCH": {"period_ms": 20}}})
    with pytest.raises(ValueError, match="messages: 'NO_SUCH' not in the DBC"):
        car.smap.validate(car.db)
