"""Ordinary drives of production cars (VW MQB and Toyota DBCs, real-car periods): a flickering brake switch,
logs without an episode and the reason why, and the whole-log mode."""

import json
import re

import numpy as np
import pandas as pd
import pytest

from pipeline.canbus.build import build_dataset
from pipeline.canbus.decode import DecodeParams
from pipeline.canbus.logs import write_log
from pipeline.cli import main
from pipeline.config import decode_config
from tests.canbus.drivelog import decode_drive, drive, stop_at, toyota, vw

WHOLE = DecodeParams(segment="whole")
WHEELS_AND_V = ("v", "w_fl", "w_fr", "w_rl", "w_rr")


def _flicker(t: float) -> bool:
    # pressed at 2 s; standstill at 5 s; the switch bounces: off 5.04-5.10, on, off 5.16-5.22, on to the end
    return 2.0 <= t < 5.04 or 5.10 <= t < 5.16 or t >= 5.22


@pytest.mark.parametrize("make_car", [vw, lambda _: toyota()], ids=["vw_mqb", "toyota"])
def test_a_flickering_brake_switch_decodes_into_one_well_formed_episode(tmp_path, make_car):
    car = make_car(tmp_path)
    msgs = drive(car, 5.3, stop_at(2.0, 5.0, 40.0), _flicker, seed=1)
    res = decode_drive(tmp_path, car, msgs)
    assert res.report.status != "quarantined", res.report.as_dict()
    assert len(res.episodes) == 1
    (a, df), = res.episodes
    assert 0 <= a.start <= a.onset <= a.stop < a.end and len(df["t"]) == a.end - a.start
    assert df["v"][a.onset - a.start] == pytest.approx(40.0, abs=0.5)
    # the dataset build (the manifest's v0 reads the onset row) goes through too
    raw = tmp_path / "raw"
    raw.mkdir()
    write_log(raw / "flicker.blf", msgs)
    out = build_dataset([raw / "flicker.blf"], tmp_path / "ds", car.signals, progress=False)
    assert len(out.manifest) == 1 and (out.manifest["onset_s"] >= 0).all()
    assert out.manifest["v0_kmh"].iloc[0] == pytest.approx(40.0, abs=0.5)


def _cruise(t: float) -> float:
    return 50.0


def _slow_down(t: float) -> float:
    return 50.0 - 6.0 * min(max(t - 3.0, 0.0), 5.0)  # 50 -> 20 km/h between 3 and 8 s


def _parked(t: float) -> float:
    return 0.0


def _slow_down_then_roll_to_a_halt(t: float) -> float:
    return _slow_down(t) if t < 8.0 else max(20.0 * (9.0 - t), 0.0)  # 20 -> 0 km/h between 8 and 9 s, unbraked


@pytest.mark.parametrize("speed, braking, dropouts, want", [
    (_cruise, lambda t: False, None,
     r"^no brake onset: f_brake never above brake_on_n=30 N \(max 0\.0 N over 1\d\.\d s\)$"),
    (_slow_down, lambda t: 3.0 <= t < 8.0, None,
     r"^1 brake application\(s\), none reached standstill \(v < v_eps_kmh=1 km/h; lowest v while braking "
     r"2[01]\.\d km/h\)$"),
    (_cruise, lambda t: False, {"ESP_19": (2.0, 6.0)},
     r"^no brake onset: .*; w_fl missing/stale on (39|40|41)% of the grid; w_fr missing/stale"),
    (stop_at(3.0, 6.0, 40.0), lambda t: t >= 3.0, {"ESP_19": (4.0, 4.5)},
     r"^all 1 brake application\(s\) to standstill dropped for gaps \(see warnings\)"),
    # parked with the pedal pressed: not "f_brake never above brake_on_n" (it was at 500 N)
    (_parked, lambda t: 3.0 <= t < 8.0, None, r"^1 press\(es\) began at standstill \(v < v_eps_kmh=1 km/h\)$"),
    # the lowest speed is that of the press that did not stop the car (20 km/h), not of the one at standstill
    (_slow_down_then_roll_to_a_halt, lambda t: 3.0 <= t < 8.0 or t >= 9.5, None,
     r"^1 brake application\(s\), none reached standstill \(v < v_eps_kmh=1 km/h; lowest v while braking "
     r"2[01]\.\d km/h\); 1 press\(es\) began at standstill \(v < v_eps_kmh=1 km/h\)$"),
], ids=["no_onset", "no_standstill", "stale_wheels", "all_dropped", "pressed_parked", "partial_and_parked"])
def test_a_log_without_an_episode_says_why(tmp_path, speed, braking, dropouts, want):
    car = vw(tmp_path)
    res = decode_drive(tmp_path, car, drive(car, 10.0, speed, braking, dropouts=dropouts))
    assert res.episodes == [] and res.report.status != "quarantined"
    reason = res.report.as_dict()["no_episode"]
    assert re.search(want, reason), reason
    assert res.report.counts["standing_presses"] == ("began at standstill" in reason)


def test_decode_prints_the_reason_and_writes_it_into_the_quality_report(tmp_path, capsys):
    car = toyota()
    raw = tmp_path / "raw"
    raw.mkdir()
    write_log(raw / "cruise.blf", drive(car, 10.0, _cruise))
    out = tmp_path / "ds"
    assert main(["decode", str(raw), "--out", str(out), "--signals", str(car.signals), "--no-track"]) == 0
    printed = capsys.readouterr().out
    assert "-> 0 episodes" in printed
    assert re.search(r"no episode from raw/cruise\.blf: no brake onset: f_brake never above brake_on_n=30 N",
                     printed)
    log, = json.loads((out / "quality.json").read_text())["logs"]
    assert log["no_episode"].startswith("no brake onset")
    assert "no episode: no brake onset" in (out / "quality.md").read_text()


def test_whole_log_mode_keeps_the_drive_as_gap_free_segments_without_f_brake(tmp_path):
    car = vw(tmp_path, channels=WHEELS_AND_V)
    with pytest.raises(ValueError, match="'f_brake' must be mapped"):
        car.smap.validate(car.db)
    car.smap.validate(car.db, WHOLE.required_channels)
    msgs = drive(car, 10.0, _slow_down, dropouts={"ESP_19": (4.0, 4.5)})
    res = decode_drive(tmp_path, car, msgs, prm=WHOLE)
    assert [a.kind for a, _ in res.episodes] == ["segment", "segment"]
    (a0, s0), (a1, s1) = res.episodes
    assert a0.start <= 2 and a0.end <= a1.start and a1.end == len(s1["t"]) + a1.start
    assert len(s0["t"]) * 0.02 == pytest.approx(4.0 + 0.08, abs=0.1)  # held 3 periods into the dropout
    assert len(s1["t"]) * 0.02 == pytest.approx(5.5, abs=0.1)
    assert set(s0) == {"t", *WHEELS_AND_V}
    assert all(np.isfinite(s[c]).all() for _, s in res.episodes for c in s)
    assert res.report.counts["segments"] == 2 and res.report.as_dict()["no_episode"] is None
    short = decode_drive(tmp_path, car, msgs, prm=DecodeParams(segment="whole", min_segment_s=60.0))
    assert short.episodes == []
    assert short.report.no_episode.startswith("no gap-free stretch of at least 60 s with every mapped channel fresh")
    empty = decode_drive(tmp_path, vw(tmp_path, channels=()), msgs, prm=WHOLE)
    assert empty.report.as_dict()["reasons"] == ["the signal map maps no channel"]


def test_decode_whole_log_writes_segments_into_the_same_manifest_and_report(tmp_path, capsys):
    car = toyota()
    raw = tmp_path / "raw"
    raw.mkdir()
    write_log(raw / "drive.blf", drive(car, 10.0, _cruise, dropouts={"WHEEL_SPEEDS": (4.0, 4.5)}))
    out = tmp_path / "ds"
    args = ["decode", str(raw), "--out", str(out), "--signals", str(car.signals), "--no-track"]
    assert main([*args, "--whole-log"]) == 0
    assert "-> 2 segments" in capsys.readouterr().out
    man = pd.read_parquet(out / "manifest.parquet")
    assert list(man["kind"]) == ["segment", "segment"]
    assert list(man["episode_id"]) == ["raw.drive.s0", "raw.drive.s1"]
    assert (man["onset_s"] == 0).all() and man["v0_kmh"].tolist() == pytest.approx([50.0, 50.0], abs=0.01)
    assert json.loads((out / "quality.json").read_text())["logs"][0]["counts"]["segments"] == 2
    first = pd.read_parquet(out / man["path"][0])
    assert len(first) == man["n_samples"][0] and np.allclose(np.diff(first["t"]), 0.02)
    from pipeline.dynamics.data import load_split

    with pytest.raises(ValueError, match="holds whole-log segments .* decode without --whole-log"):
        load_split(out, man["split"][0])  # not training data
    assert main(args) == 0  # the same log cut into applications: none, and the reason
    assert "no episode from raw/drive.blf: no brake onset" in capsys.readouterr().out


def test_params_decode_segment_selects_the_mode_and_rejects_others():
    assert decode_config({"decode": {"segment": "whole", "min_segment_s": 2.5}}).params == DecodeParams(
        segment="whole", min_segment_s=2.5)
    assert decode_config({"decode": {}}).params.segment == "applications"
    with pytest.raises(ValueError, match="decode.segment = 'drive': must be one of applications, whole"):
        decode_config({"decode": {"segment": "drive"}})
