"""A message's period when the DBC has no GenMsgCycleTime: from the log (slow messages too), or the signal map's
override; a stated period the log disagrees with, either way; the periods in quality.md."""

import re

import numpy as np
import pytest

from pipeline.canbus.build import build_dataset
from pipeline.canbus.decode import DecodeParams
from pipeline.canbus.logs import write_log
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
    p = message_period(msg, every_30ms, None)
    assert (p.source, p.seconds) == ("dbc", msg.cycle_time / 1e3) and p.log_median_s == pytest.approx(0.03)
    assert message_period(msg, every_30ms, 25.0).source == "map"
    esp21 = vw(tmp_path).db.get_message_by_name("ESP_21")
    jitter = np.cumsum(np.random.default_rng(0).uniform(0.024, 0.032, 200))
    jitter = np.concatenate([jitter[:100], jitter[100:] + 3.0])  # a 3 s logger pause does not count
    assert message_period(esp21, jitter, None).seconds == pytest.approx(0.028, abs=0.001)
    few = message_period(esp21, every_30ms[:5], None)
    assert (few.source, few.seconds) == ("default", 0.01) and "assumed 10 ms" in few.note("ESP_21")


def test_bad_period_overrides_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="messages.ESP_21 needs period_ms: a positive number"):
        vw(tmp_path, extra={"messages": {"ESP_21": {"period_ms": 0}}})
    car = vw(tmp_path, extra={"messages": {"NO_SUCH": {"period_ms": 20}}})
    with pytest.raises(ValueError, match="messages: 'NO_SUCH' not in the DBC"):
        car.smap.validate(car.db)


def test_a_stated_period_is_warned_about_both_ways(testcar):
    db, _ = testcar
    msg = next(m for m in db.messages if m.cycle_time)
    stated = msg.cycle_time / 1e3
    twice_as_often, twice_as_slow = np.arange(50) * stated / 2, np.arange(50) * stated * 2
    for ts, every in ((twice_as_often, stated / 2), (twice_as_slow, stated * 2)):
        note = message_period(msg, ts, None).note(msg.name)
        assert note == (f"{msg.name}: dbc period {stated * 1e3:.1f} ms, but frames arrive every {every * 1e3:.1f} ms "
                        f"(median); set messages: {{{msg.name}: {{period_ms: ...}}}} in the map")
    assert message_period(msg, np.arange(50) * stated * 1.2, None).note(msg.name) is None  # jitter is no mismatch


def test_a_slow_message_keeps_its_own_period_from_the_log(tmp_path):
    esp21 = vw(tmp_path).db.get_message_by_name("ESP_21")
    every_2s = np.cumsum(np.random.default_rng(1).uniform(1.9, 2.1, 30))
    p = message_period(esp21, every_2s, None)
    assert (p.source, p.seconds) == ("log", pytest.approx(2.0, abs=0.05))
    paused = np.concatenate([every_2s[:15], every_2s[15:] + 20.0])  # a 20 s pause is not its period
    assert message_period(esp21, paused, None).seconds == pytest.approx(2.0, abs=0.05)
    # decoded: a speed sent every 2 s gets 2 s, and no gaps (with the 10 ms default every frame was a gap)
    car = vw(tmp_path, channels=("v",))
    msgs = drive(car, 40.0, lambda t: 50.0, period_s=(1.9, 2.1))
    res = decode_drive(tmp_path, car, msgs, prm=DecodeParams(segment="whole"))
    per = res.report.as_dict()["periods"]["ESP_21"]
    assert per["source"] == "log" and per["period_ms"] == pytest.approx(2000.0, abs=50.0)
    assert _gaps(res) == [] and len(res.episodes) == 1


def test_quality_md_lists_each_messages_period_and_its_source(tmp_path):
    car = vw(tmp_path, extra={"messages": {"ESP_21": {"period_ms": 20}}})
    raw = tmp_path / "raw"
    raw.mkdir()
    write_log(raw / "drive.blf", _drive(car))
    build_dataset([raw / "drive.blf"], tmp_path / "ds", car.signals, progress=False, root=tmp_path)
    md = (tmp_path / "ds" / "quality.md").read_text()
    line, = (x for x in md.splitlines() if x.startswith("- raw/drive.blf: "))
    periods = dict(re.findall(r"(\w+) (\d+\.\d ms \([^)]*\))", line))
    assert set(periods) == set(car.smap.messages())
    assert re.fullmatch(r"20\.0 ms \(map; log median 2\d\.\d ms\)", periods["ESP_21"]), line
    assert re.fullmatch(r"2\d\.\d ms \(log\)", periods["ESP_19"]), line
    assert "## Message periods" in md and "1 episodes from" in md
