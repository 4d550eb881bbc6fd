"""Output folders never lose data: an ``--out`` that is, holds or lies inside an input is refused; a folder the
project did not write, a file or a link is never replaced; the project's own outputs (also as DVC checks them out,
without any marker) still are. Episode ids stay unique when logs share a stem, so every log's episodes are
written and every manifest hash matches its file. Each case: the exact error, and every input file unaltered."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest

from pipeline.canbus.build import build_dataset
from pipeline.canbus.corpus import episode_stems, find_logs
from pipeline.canbus.dbc import file_sha256
from pipeline.canbus.logs import write_log
from pipeline.cli import main
from pipeline.dataset import MANIFEST
from pipeline.fileio import MARKER, atomic_dir
from tests.conftest import DBC, SIGNALS
from tests.hostile.made_logs import braking_run, hashes


@pytest.fixture(scope="module")
def msgs(testcar):
    return braking_run(testcar)


@pytest.fixture
def project(tmp_path, msgs):
    """``proj/logs``: two logs, a run sheet, the DBC with its signal map, and the driver's notes."""
    logs = tmp_path / "proj" / "logs"
    write_log(logs / "run0.blf", msgs)
    write_log(logs / "run1.log", msgs)
    (logs / "run0.blf.json").write_text(json.dumps({"campaign": "camp", "scenario": "high_adhesion_straight"}))
    shutil.copy(DBC, logs / DBC.name)
    shutil.copy(SIGNALS, logs / "signals.yaml")
    (logs / "notes.txt").write_text("driver's notes\n")
    return tmp_path / "proj"


def _decode(capsys, *args: str) -> tuple[int, str]:
    capsys.readouterr()
    rc = main(["decode", *args, "--no-track"])
    return rc, capsys.readouterr().err


def _no_temps(folder) -> bool:
    return not [p for p in folder.rglob(".*") if p.name.endswith((".partial", ".old"))]


@pytest.mark.parametrize("out,how", [("logs", "is"), (".", "contains"), ("logs/decoded", "lies inside")])
def test_decode_out_that_is_holds_or_lies_inside_the_logs_is_refused(project, capsys, out, how):
    before = hashes(project)
    logs, dest = project / "logs", project / out
    rc, err = _decode(capsys, str(logs), "--out", str(dest), "--signals", str(logs / "signals.yaml"))
    assert rc == 2
    assert err == (f"reinvbc decode: error: the output {dest} {how} the input {logs}: choose a folder apart from the "
                   "inputs\n")
    assert hashes(project) == before and _no_temps(project) and not (project / "logs" / "decoded").exists()


def test_decode_out_holding_the_signal_map_and_dbc_is_refused(project, capsys):
    maps = project / "maps"
    maps.mkdir()
    shutil.move(project / "logs" / "signals.yaml", maps / "signals.yaml")
    shutil.move(project / "logs" / DBC.name, maps / DBC.name)
    before = hashes(project)
    rc, err = _decode(capsys, str(project / "logs" / "run0.blf"), "--out", str(maps), "--signals",
                      str(maps / "signals.yaml"))
    assert rc == 2 and f"the output {maps} contains the input {maps / 'signals.yaml'}" in err
    assert hashes(project) == before


def test_decode_metrics_over_an_input_is_refused(project, capsys):
    """``--metrics`` onto a run sheet (or into the logs) would replace it with the counts: refused, nothing written."""
    before = hashes(project)
    logs, sheet = project / "logs", project / "logs" / "run0.blf.json"
    rc, err = _decode(capsys, str(logs), "--out", str(project / "ds"), "--signals", str(logs / "signals.yaml"),
                      "--metrics", str(sheet))
    assert rc == 2 and f"the metrics file {sheet} lies inside the input {logs}" in err
    assert hashes(project) == before and not (project / "ds").exists()


def test_force_never_replaces_the_working_folder_or_a_project(project, capsys, monkeypatch):
    """Even with --force, an --out that holds the working folder (or a .git, .dvc, params.yaml) is refused: it
    would delete the project; ``.`` is the working folder, said as such."""
    work = project / "work"
    (work / ".git").mkdir(parents=True)
    (work / "keep.txt").write_text("mine\n")
    monkeypatch.chdir(work)
    logs = project / "logs"
    for out in (".", str(work)):
        rc, err = _decode(capsys, str(logs / "run0.blf"), "--out", out, "--signals", str(logs / "signals.yaml"),
                          "--force")
        assert rc == 2 and "holds the working folder or a project" in err, err
    assert (work / "keep.txt").read_text() == "mine\n" and (work / ".git").is_dir()


def test_decode_out_an_existing_file_is_refused(project, capsys):
    report = project / "report.txt"
    report.write_text("my report\n")
    before = hashes(project)
    rc, err = _decode(capsys, str(project / "logs"), "--out", str(report), "--signals", str(SIGNALS))
    assert rc == 2 and err == (f"reinvbc decode: error: {report} is a file, not a folder: refusing to replace it "
                               "with one\n")
    assert hashes(project) == before and _no_temps(project)
    rc, err = _decode(capsys, str(project / "logs"), "--out", str(report / "ds"), "--signals", str(SIGNALS))
    assert rc == 2 and f"{report} is a file, not a folder" in err and hashes(project) == before


def test_decode_into_a_folder_it_did_not_write_needs_force(project, capsys):
    mine = project / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("\\section{Results}\n")
    before = hashes(project)
    rc, err = _decode(capsys, str(project / "logs"), "--out", str(mine), "--signals", str(SIGNALS))
    assert rc == 2 and err == (f"reinvbc decode: error: {mine} exists and was not written by reinvbc (it has no "
                               f"{MANIFEST}): refusing to replace it and its files; choose a new folder or move this "
                               "one away\n")
    assert hashes(project) == before
    rc, _ = _decode(capsys, str(project / "logs"), "--out", str(mine), "--signals", str(SIGNALS), "--force")
    assert rc == 0 and (mine / MANIFEST).is_file() and not (mine / "thesis.tex").exists()


def test_decode_never_replaces_another_stages_output(project, capsys):
    dynamics = project / "dynamics"  # a trained model, as train-dynamics writes it
    dynamics.mkdir()
    (dynamics / "model.pt").write_bytes(b"weights")
    (dynamics / "config.json").write_text("{}")
    before = hashes(project)
    rc, err = _decode(capsys, str(project / "logs"), "--out", str(dynamics), "--signals", str(SIGNALS))
    assert rc == 2 and f"{dynamics} exists and was not written by reinvbc (it has no {MANIFEST})" in err
    assert hashes(project) == before


def test_decode_replaces_its_own_dataset_also_as_dvc_checks_it_out(project, capsys):
    logs, ds = project / "logs", project / "decoded"
    assert _decode(capsys, str(logs), "--out", str(ds), "--signals", str(SIGNALS))[0] == 0
    first = pd.read_parquet(ds / MANIFEST)
    assert not (ds / MARKER).exists()  # the manifest is the marker: no new file in DVC-tracked data/decoded
    checked_out = project / "data" / "decoded"  # files copied back one by one, as `dvc checkout` does
    shutil.copytree(ds, checked_out)
    before = hashes(logs)
    assert _decode(capsys, str(logs), "--out", str(checked_out), "--signals", str(SIGNALS))[0] == 0
    again = pd.read_parquet(checked_out / MANIFEST)
    assert list(again["file_sha256"]) == list(first["file_sha256"]) and hashes(logs) == before
    assert _no_temps(project)


def test_report_plot_never_overwrites_the_log(project, capsys):
    log = project / "logs" / "run0.blf"
    before = hashes(project)
    capsys.readouterr()
    assert main(["report", str(log), "--signals", str(SIGNALS), "--plot", str(log)]) == 2
    assert "--plot " + str(log) + ": not a .png path" in capsys.readouterr().err
    assert hashes(project) == before
    png = project / "logs" / "signals.png"
    shutil.copy(SIGNALS, png)  # a map misnamed .png is still an input
    before = hashes(project)
    assert main(["report", str(log), "--signals", str(png), "--plot", str(png)]) == 2
    assert f"--plot {png} is the input {png}" in capsys.readouterr().err
    assert hashes(project) == before


def test_atomic_dir_keeps_what_it_did_not_write(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as tmp:
        (tmp / "a.txt").write_text("1")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.txt"]
    with atomic_dir(out) as tmp:  # its own folder: replaced
        (tmp / "b.txt").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "b.txt"]
    (out / MARKER).unlink()
    with pytest.raises(ValueError, match=f"{out} exists and was not written by reinvbc"), atomic_dir(out):
        pytest.fail("must not get here")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]
    (tmp_path / "empty").mkdir()  # an empty folder loses nothing
    with atomic_dir(tmp_path / "empty") as tmp:
        (tmp / "c.txt").write_text("3")
    link = tmp_path / "link"
    link.symlink_to(out)
    with pytest.raises(ValueError, match=f"{link} is a symbolic link"), atomic_dir(link, force=True):
        pass
    with pytest.raises(RuntimeError, match="did not write its manifest.json"), \
            atomic_dir(tmp_path / "new", marker="manifest.json"):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "link", "out"]


@pytest.mark.parametrize("marker", ["campaign.json", "model.pt", "policy.pt", "promotion.json", "bundle.json"])
def test_each_stage_replaces_its_own_output_from_before_markers(tmp_path, marker):
    """collect, train-dynamics, train-policy, evaluate and pull name their manifest as the marker: their folders
    written before this change (or checked out by DVC) are recognised, another stage's are not."""
    out = tmp_path / "out"
    out.mkdir()
    (out / marker).write_text("old")
    (out / "other").write_text("old")
    with pytest.raises(ValueError, match="was not written by reinvbc"), atomic_dir(out, marker="manifest.parquet"):
        pass
    with atomic_dir(out, marker=marker) as tmp:
        (tmp / marker).write_text("new")
    assert sorted(p.name for p in out.iterdir()) == [marker] and (out / marker).read_text() == "new"


def test_a_bundle_is_not_written_over_a_folder_pull_did_not_write(tmp_path):
    from pipeline.deploy.bundle import write_bundle
    from tests.deploy.conftest import fixed_choice_policy, window_batch

    out = tmp_path / "deploy"
    out.mkdir()
    (out / "car_setup.md").write_text("tyre pressures\n")
    before = hashes(out)
    policy, states = fixed_choice_policy((0, 1, 2, 0)), window_batch(64)
    with pytest.raises(ValueError, match=f"{out} exists and was not written by reinvbc"):
        write_bundle(policy, out, states, DBC, SIGNALS, {})
    assert hashes(out) == before
    write_bundle(policy, tmp_path / "b", states, DBC, SIGNALS, {})
    write_bundle(policy, tmp_path / "b", states, DBC, SIGNALS, {})  # its own bundle: replaced
    assert (tmp_path / "b" / "bundle.json").is_file()


def _check_dataset(res, out, n_logs: int) -> pd.DataFrame:
    """Every episode reported is written, ids unique, each file's hash the manifest's."""
    man = pd.read_parquet(out / MANIFEST)
    assert res.counts()["episodes"] == len(man) == n_logs == len(list((out / "episodes").glob("*.parquet")))
    assert man["episode_id"].is_unique and man["source_file"].is_unique
    assert all(file_sha256(out / p) == sha for p, sha in zip(man["path"], man["file_sha256"], strict=True))
    return man


def test_logs_with_one_stem_in_three_formats_keep_all_their_episodes(msgs, testcar, tmp_path):
    camp = tmp_path / "camp"
    for suffix in (".blf", ".asc", ".log"):
        write_log(camp / f"good{suffix}", msgs)
    write_log(camp / "other.blf", msgs)
    before = hashes(camp)
    res = build_dataset(find_logs([camp]), tmp_path / "ds", SIGNALS, progress=False, root=tmp_path)
    man = _check_dataset(res, tmp_path / "ds", 4)
    assert sorted(man["episode_id"]) == ["camp.good_asc.0", "camp.good_blf.0", "camp.good_log.0", "camp.other.0"]
    assert hashes(camp) == before


def test_logs_with_one_stem_in_two_cars_keep_all_their_episodes(msgs, testcar, tmp_path):
    day = tmp_path / "track_day"
    for car, suffix in (("carA", ".blf"), ("carB", ".log")):
        log = write_log(day / car / f"stop{suffix}", msgs)
        (log.parent / f"{log.name}.json").write_text(json.dumps({"campaign": "track_day"}))
    res = build_dataset(find_logs([day]), tmp_path / "ds", SIGNALS, progress=False, root=tmp_path)
    man = _check_dataset(res, tmp_path / "ds", 2)
    assert sorted(man["episode_id"]) == ["track_day.carA_stop.0", "track_day.carB_stop.0"]


def test_episode_ids_that_cannot_be_told_apart_are_refused(tmp_path):
    logs = [tmp_path / "good.blf", tmp_path / "good.asc", tmp_path / "good_blf.log"]
    assert episode_stems(logs[:2]) == {logs[0]: f"{tmp_path.name}.good_blf", logs[1]: f"{tmp_path.name}.good_asc"}
    assert episode_stems([logs[0]]) == {logs[0]: f"{tmp_path.name}.good"}  # alone: today's id
    with pytest.raises(ValueError, match=r"episode ids of .*good\.blf and .*good_blf\.log collide"):
        episode_stems(logs)
