"""The manifest's start times: ``t0_log_s`` on the log's own clock always, ``t0_epoch`` only when the logger
wrote an absolute start time, and ``t0_source`` saying where it came from (or why there is none)."""

import math
import re

import pandas as pd
import pytest

from pipeline.canbus.build import build_dataset
from pipeline.canbus.clock import log_clock
from pipeline.canbus.logs import write_log
from pipeline.canbus.reader import read_frames
from tests.canbus.drivelog import drive, stop_at, vw

START = 1.7e9  #: epoch of the drive's time zero (2023-11-14T22:13:20Z)


def _manifest(tmp_path, name, strip_date=False, start=START):
    raw = tmp_path / "raw"
    raw.mkdir(exist_ok=True)
    car = vw(tmp_path)
    msgs = drive(car, 6.0, stop_at(2.0, 5.0, 40.0), lambda t: t >= 2.0, start=start)
    path = write_log(raw / name, msgs)
    if strip_date:  # an ASC whose logger wrote no date: no `date` line, a bare `Begin Triggerblock`
        text = re.sub(r"^date .*\n", "", path.read_text())
        path.write_text(re.sub(r"^Begin Triggerblock .*$", "Begin Triggerblock", text, flags=re.M))
    out = build_dataset([path], tmp_path / f"ds_{path.stem}", car.signals, progress=False)
    row, = out.manifest.to_dict("records")
    return row, msgs[0].timestamp


def test_an_asc_with_a_date_header_gives_the_epoch(tmp_path):
    row, first = _manifest(tmp_path, "dated.asc")
    assert row["t0_source"] == "asc header date (read as UTC)"
    assert 1.4 < row["t0_log_s"] < 2.0  # ASC timestamps are relative: 0.5 s pre-roll before the 2 s onset
    # the header holds the first frame's time (to the millisecond): log time 0 is that frame
    assert row["t0_epoch"] - row["t0_log_s"] == pytest.approx(first, abs=1e-3)
    assert row["kind"] == "application"


def test_an_asc_without_a_date_header_has_no_epoch_and_says_why(tmp_path):
    row, _ = _manifest(tmp_path, "undated.asc", strip_date=True)
    assert math.isnan(row["t0_epoch"]) and 1.4 < row["t0_log_s"] < 2.0
    assert row["t0_source"] == "none: the logger wrote no absolute start time (an ASC without a date header)"


def test_blf_and_epoch_timestamps_are_their_own_epoch_relative_ones_are_not(tmp_path):
    row, _ = _manifest(tmp_path, "drive.blf")
    assert row["t0_source"] == "blf header" and row["t0_epoch"] == row["t0_log_s"] > START
    row, _ = _manifest(tmp_path, "relative.log", start=0.0)  # candump of a logger without a clock
    assert math.isnan(row["t0_epoch"]) and row["t0_log_s"] < 10
    assert row["t0_source"].startswith("none: the logger wrote no absolute start time (.log timestamps from 0.0")
    assert log_clock(tmp_path / "x.trc", START) == (0.0, "log timestamps")


def test_the_manifest_names_its_time_columns(tmp_path):
    _manifest(tmp_path, "drive.blf")
    man = pd.read_parquet(tmp_path / "ds_drive" / "manifest.parquet")
    assert {"kind", "t0_log_s", "t0_epoch", "t0_source", "onset_s", "stop_s"} <= set(man.columns)


def _canoe_asc(path, date: str, encoding: str = "utf-8"):
    text = (f"date {date}\nbase hex  timestamps absolute\nno internal events logged\n"
            "   0.010000 1  100             Rx   d 1 00\nEnd TriggerBlock\n")
    path.write_bytes(text.encode(encoding))
    return path


@pytest.mark.parametrize("date, encoding", [
    ("Tue Nov 14 10:13:20.005 pm 2023", "utf-8"), ("Di Nov 14 22:13:20.005 2023", "utf-8"),
    ("Mon Mär 04 09:00:00 2024", "utf-8"), ("Mo Mär 04 09:00:00 2024", "cp1252"),
], ids=["12_hour", "german_day", "german_month", "german_month_cp1252"])
def test_asc_date_headers_as_canoe_writes_them(tmp_path, date, encoding):
    # CANoe on a German PC writes the ANSI code page: "Mär" is the byte 0xE4, not UTF-8
    path = _canoe_asc(tmp_path / "canoe.asc", date, encoding)
    want = 1709542800.0 if "Mär" in date else START + 0.005
    assert log_clock(path, 0.01) == (pytest.approx(want), "asc header date (read as UTC)")
    frames, rr = read_frames(path)  # and the reader gets past that header too
    assert rr.error is None and frames.t.tolist() == [0.01]


def test_an_asc_date_header_not_understood_says_so_not_that_there_is_none(tmp_path):
    path = _canoe_asc(tmp_path / "odd.asc", "Tue 14.11.2023 22:13:20")
    epoch, source = log_clock(path, 0.01)
    assert epoch is None
    assert source.startswith("none: date header not understood: 'date Tue 14.11.2023 22:13:20' (expected e.g.")
