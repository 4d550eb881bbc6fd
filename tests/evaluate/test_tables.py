"""The paper-layout table writer: means and stds, bold best, the paper's columns labelled as the paper's."""

import csv
import io

import pytest

from pipeline.evaluate.tables import csv_text, markdown, read_paper, summarise
from tests.conftest import SHARED

PAPER = SHARED / "reference" / "paper-tables.csv"


def m(d, dev, lock=False, t=0.0, eff=0.9):
    return {"distance_m": d, "deviation_deg": dev, "lockup": lock, "lock_time_s": t, "stopping_efficiency": eff}


def cells():
    return {"split_friction_straight": {"policy": summarise([m(50, 0.4), m(52, 0.6)]),
                                        "abs": summarise([m(54, 0.5), m(54, 0.5)]),
                                        "no_control": summarise([m(48, 60, True, 2.0), m(49, 70, True, 3.0)])}}


def test_summary_means_stds_and_any_lockup():
    c = summarise([m(10, 1), m(12, 3, True, 0.4)])
    assert (c.distance_m, c.deviation_deg, c.lockup, c.lock_time_s, c.n) == (11, 2, True, 0.2, 2)
    assert c.distance_std == pytest.approx(2 ** 0.5)
    assert summarise([m(10, 1)]).distance_std == 0.0
    with pytest.raises(ValueError):
        summarise([])


def test_markdown_bolds_the_best_and_labels_the_paper_columns():
    paper = read_paper(PAPER) if PAPER.is_file() else {}
    text = markdown(cells(), ["policy", "abs", "no_control"], {"split_friction_straight": 60}, paper)
    head, _, row = text.splitlines()
    assert head.startswith("| scenario | km/h | policy distance (m) | policy deviation (°)")
    cols = [c.strip() for c in row.strip("|").split("|")]
    assert cols[:6] == ["split_friction_straight", "60", "51.0 ± 1.4", "**0.50 ± 0.14**", "no", "0.90"]
    assert cols[10] == "**48.5 ± 0.7**" and cols[12] == "yes (2.50)"  # no_control: shortest, but locked
    if paper:
        assert "paper CarSim HIL: reinvbc" in head and "paper real car: reinvbc" in head
        assert "53.9 ± 3.2 m, 0.6°" in cols and "33.8 ± 1.0 m, 8.9°" in cols


def test_csv_is_long_format_with_the_paper_rows_marked():
    paper = read_paper(PAPER) if PAPER.is_file() else {}
    rows = list(csv.DictReader(io.StringIO(csv_text(cells(), {"split_friction_straight": 60}, paper))))
    ours = [r for r in rows if r["source"] == "ours"]
    assert {r["controller"] for r in ours} == {"policy", "abs", "no_control"}
    assert next(r for r in ours if r["controller"] == "no_control")["lockup"] == "1"
    if paper:
        theirs = {(r["source"], r["controller"]) for r in rows if r["source"] != "ours"}
        assert ("hil_out", "reinvbc") in theirs and ("real_out", "reinvbc") in theirs
        assert all(r["scenario"] == "split_friction_straight" for r in rows)
