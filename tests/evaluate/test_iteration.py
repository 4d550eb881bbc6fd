"""The iteration loop's parts: the evaluation runs become a real raw campaign (logs through the DBC + run
sheets) that decodes, ``reinvbc iterate`` adds it beside the base campaign and switches it on in params.yaml
(comments kept), and the decode stage then takes both campaigns."""

import dataclasses
import json
import re
import shutil

import pytest
import yaml

from pipeline.canbus.build import build_dataset
from pipeline.canbus.corpus import find_logs
from pipeline.cli import main
from pipeline.config import decode_config
from pipeline.dataset import read_manifest
from pipeline.evaluate.iteration import CAMPAIGN_FILE, add_campaign, campaign_name, switch_on, write_campaign
from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST, run_suite
from pipeline.sim.controllers import make_controller
from pipeline.stages import decode
from tests.conftest import SIGNALS


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, testcar):
    """abs standing in for policy version 7: the in-distribution suite, 2 repetitions, written as a campaign."""
    db, smap = testcar
    run = run_suite(IN_DIST, {"policy": make_controller("abs")}, 2, 4)
    folder = tmp_path_factory.mktemp("eval") / "campaign"
    folder.mkdir()
    summary = write_campaign(run, "policy", folder, db, smap, 7, smap.dbc_path)
    return folder, summary, run


def test_the_evaluation_runs_are_a_raw_campaign_with_run_sheets(campaign):
    folder, summary, run = campaign
    assert summary["campaign"] == campaign_name(7) == "policy_v7" and len(summary["runs"]) == 3 * 2
    logs = sorted(folder.glob("*.blf"))
    sheets = [json.loads(p.with_name(p.name + ".json").read_text()) for p in logs]
    assert {s["controller"] for s in sheets} == {"reinvbc-policy/7"}
    assert {s["campaign"] for s in sheets} == {"policy_v7"} and {s["track"] for s in sheets} == {"test_track"}
    assert sorted(s["split"] for s in sheets) == ["train"] * 3 + ["val"] * 3  # last repetition per scenario
    assert sorted({s["scenario"] for s in sheets}) == sorted(IN_DIST.scenarios)
    assert len({s["start_time"] for s in sheets}) == 6


def test_every_run_of_a_suite_gets_its_own_log(testcar, tmp_path):
    """Out of distribution two scenarios share a surface: the run ids name the scenario."""
    db, smap = testcar
    run = run_suite(OUT_OF_DIST, {"policy": make_controller("no_control")}, 1, 4)
    summary = write_campaign(run, "policy", tmp_path, db, smap, 3, smap.dbc_path)
    assert len(set(summary["runs"])) == 7 and len(list(tmp_path.glob("*.blf"))) == 7


def test_the_campaign_decodes_into_episodes_like_the_evaluation_runs(campaign, tmp_path):
    folder, _, run = campaign
    res = build_dataset(find_logs([folder]), tmp_path / "dec", SIGNALS, progress=False, root=folder.parent)
    man = read_manifest(tmp_path / "dec")
    assert len(man) == 6 and set(man["controller"]) == {"reinvbc-policy/7"}
    assert res.counts()["quarantined"] == 0
    assert man["v0_kmh"].between(39, 41).all()


def test_add_campaign_copies_switches_on_and_refuses_to_overwrite(campaign, tmp_path):
    folder, _, _ = campaign
    raw = tmp_path / "raw"
    (raw / "base").mkdir(parents=True)
    params = tmp_path / "params.yaml"
    long = "[high_adhesion_straight, low_adhesion_straight, split_friction_straight, high_to_low_straight]"  # > 80
    params.write_text("# top comment\ndecode:\n  workers: 1   # keep me\n  extra_campaigns: []  # switch\n"
                      f"collect:\n  scenarios: {long}\n")
    dest = add_campaign(folder, raw, params, dvc=False)
    assert dest == raw / "policy_v7" and (dest / CAMPAIGN_FILE).is_file()
    assert len(list(dest.glob("*.blf"))) == 6 and not list(raw.glob(".*partial"))
    text = params.read_text()
    assert "# top comment" in text and "# keep me" in text and f"  scenarios: {long}\n" in text
    assert re.search(r"\n  extra_campaigns: \[policy_v7\] +# switch\n", text)
    assert yaml.safe_load(text)["decode"]["extra_campaigns"] == ["policy_v7"]
    with pytest.raises(ValueError, match="exists already"):
        add_campaign(folder, raw, params, dvc=False)
    assert switch_on(params, "policy_v7") == ["policy_v7"]  # once only
    with pytest.raises(FileNotFoundError, match="evaluation campaign"):
        add_campaign(tmp_path, raw, params, name="x", dvc=False)
    with pytest.raises(FileNotFoundError, match="parameter file"):  # checked before anything is copied
        add_campaign(folder, raw, tmp_path / "none.yaml", name="y", dvc=False)
    assert not (raw / "y").exists()


def test_cli_iterate_and_decode_take_both_campaigns(campaign, tmp_path):
    folder, _, _ = campaign
    raw = tmp_path / "raw"
    base = raw / "base"
    base.mkdir(parents=True)
    for log in sorted(folder.glob("*high*"))[:2]:  # one run + sheet stands in for the base campaign
        shutil.copy2(log, base / log.name.replace("policy_v7", "base"))
    params = tmp_path / "params.yaml"
    params.write_text("decode:\n  workers: 1\n")
    assert main(["iterate", "--campaign", str(folder), "--raw", str(raw), "--params", str(params), "--name",
                 "iter1", "--no-dvc"]) == 0
    cfg = decode_config(yaml.safe_load(params.read_text()))
    assert cfg.extra_campaigns == ("iter1",)
    sheets = [json.loads(p.read_text()) for p in (raw / "iter1").glob("*.json")]
    assert {s["campaign"] for s in sheets} == {"iter1"}  # renamed with the folder
    decode.run([base], cfg, tmp_path / "dec", track=False)
    man = read_manifest(tmp_path / "dec")
    assert len(man) == 1 + 6 and (man["campaign"] == "iter1").sum() == 6
    assert {p.split("/")[0] for p in man["source_file"]} == {"base", "iter1"}  # relative to data/raw
    with pytest.raises(FileNotFoundError, match="reinvbc iterate"):
        decode.run([base], dataclasses.replace(cfg, extra_campaigns=("nope",)), tmp_path / "dec2", track=False)
    with pytest.raises(ValueError, match="each a folder name under data/raw"):
        decode_config({"decode": {"extra_campaigns": ["../x"]}})
