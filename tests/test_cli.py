import argparse
import json
import re
import subprocess
import sys

import pytest

from pipeline.cli import COMMANDS, build_parser, main, path_hint
from tests.conftest import ROOT


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    (act,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(act.choices)


def _help(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def test_help_lists_each_command_once_in_one_aligned_column(capsys):
    out = _help(capsys, [])
    names = set(_subparsers())
    assert names == {name for _, rows in COMMANDS for name, _ in rows}  # every command in the table, none extra
    listed = [ln.split()[0] for ln in out.splitlines() if ln.startswith("  ") and ln.split()[0] in names]
    assert sorted(listed) == sorted(names)  # each once
    lines = [ln for ln in out.splitlines() if ln.startswith("  ") and ln.split()[0] in names]
    column = {len(ln) - len(ln[2 + len(ln.split()[0]):].lstrip()) for ln in lines}
    assert len(column) == 1  # every help text starts in the same column
    for group in ("Pipeline stages", "Deployment", "dvc repro"):
        assert group in out
    assert "{" not in out and "positional arguments" not in out  # argparse's own list is not printed as well


def test_every_command_and_every_option_says_what_it_is(capsys):
    """Walks the parser: each subcommand has a description, each of its options and arguments a help text that
    says more than its default; each subcommand's --help prints."""
    for name, sub in _subparsers().items():
        assert sub.description and len(sub.description) > 20, name
        for act in sub._actions:
            text = re.sub(r"\(default: [^)]*\)", "", act.help or "").strip()
            assert len(text) > 3, f"{name} {act.option_strings or act.dest}: {act.help!r}"
        assert f"usage: reinvbc {name} " in _help(capsys, [name])


def test_report_outside_the_project_says_how_to_find_the_signal_map(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.blf").write_bytes(b"")
    assert main(["report", "x.blf"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "signal map not found: data/dbc/signals.yaml" in err
    assert "pass --signals (default data/dbc/signals.yaml) with a path, or run from the project root" in err
    assert main(["train-policy", "--metrics", str(tmp_path / "m.json"), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "--params (default params.yaml)" in err and "--decoded" not in err  # only the path it failed on
    assert main(["report", "x.blf", "--signals", "mine.yaml"]) == 2  # a path the user gave: no hint
    assert "mine.yaml" in (err := capsys.readouterr().err) and "project root" not in err


def test_path_hint_only_for_relative_defaults_missing_here(tmp_path):
    args = build_parser().parse_args(["evaluate"])
    assert path_hint(args, "parameter file not found: params.yaml", tmp_path).startswith(" — a default path")
    assert "--policy (default data/policy)" in path_hint(args, "no policy in data/policy", tmp_path)
    (tmp_path / "params.yaml").write_text("")
    assert path_hint(args, "parameter file not found: params.yaml", tmp_path) == ""  # it is there: another cause
    assert path_hint(args, "something else", tmp_path) == ""
    assert path_hint(args, f"{tmp_path}/x/params.yaml: bad", tmp_path) == ""  # another file of that name
    assert path_hint(args, "data/policy/config.json: not found", tmp_path) != ""  # a file under the default


def test_train_policy_prints_the_verdict_and_json_on_request(monkeypatch, capsys):
    """The command's output for the stage's real result shape (``tests/policy/test_verdict.py``); the stage
    itself runs in tests/e2e."""
    from pipeline.stages import train_policy
    from tests.policy.test_verdict import result

    monkeypatch.setattr(train_policy, "run", lambda *a, **k: result())
    assert main(["train-policy", "--out", "o", "--metrics", "m.json"]) == 0
    out = capsys.readouterr().out
    assert len(out.splitlines()) <= 10 and "policy/abs" in out and "o/checks.md" in out and "m.json" in out
    assert main(["train-policy", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == result()


def test_simulate_prints_metrics_and_writes_a_log_and_a_plot(tmp_path, capsys):
    log, png = tmp_path / "run.asc", tmp_path / "run.png"
    assert main(["simulate", "--scenario", "low_adhesion_straight", "--speed", "40", "--controller", "abs",
                 "--log", str(log), "--plot", str(png), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["stopped"] and not m["lockup"] and 10 < m["distance_m"] < 25
    assert log.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    sheet = json.loads((tmp_path / "run.asc.json").read_text())
    assert sheet["controller"] == "abs" and sheet["scenario"] == "low_adhesion_straight"
    before = log.read_bytes()
    assert main(["simulate", "--scenario", "high_adhesion_straight", "--log", str(log)]) == 2  # never overwritten
    assert "exists: refusing to overwrite it" in capsys.readouterr().err and log.read_bytes() == before


def test_simulate_brakes_with_a_policy_folder(tmp_path, capsys):
    """``--policy`` takes any policy folder (the stage's or ``bench/sac_reference.py --out``'s); an untrained
    slip-decision policy already stops without locking a wheel (every choice is a slip target)."""
    import torch

    from pipeline.policy import checkpoint
    from pipeline.policy.act import Policy
    from pipeline.policy.features import input_scales, state_dim
    from tests.actors import random_actor

    torch.manual_seed(0)
    pol = Policy(random_actor(state_dim(20, True), (16,)),
                 *input_scales(torch.zeros(18), torch.ones(18), "floored"), 20, "slip", True)
    checkpoint.save(pol, tmp_path / "policy", (16,))
    assert main(["simulate", "--scenario", "high_adhesion_straight", "--speed", "40", "--policy",
                 str(tmp_path / "policy"), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["stopped"] and not m["lockup"] and 5.0 < m["distance_m"] < 15.0


def test_bad_input_exits_with_a_message(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--scenario", "moon"])
    assert e.value.code == 2
    bad = tmp_path / "params.yaml"
    bad.write_text("collect:\n  runs_per_cell: 3\n  flux_capacitor: 1\n")
    assert main(["collect", "--params", str(bad), "--out", str(tmp_path)]) == 2
    assert "flux_capacitor" in capsys.readouterr().err


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "pipeline.cli", "simulate", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "--controller" in out


def test_decode_quarantines_bad_logs_and_fails_only_when_nothing_is_usable(tmp_path, capsys):
    raw = tmp_path / "raw"
    raw.mkdir()
    assert main(["simulate", "--scenario", "high_adhesion_straight", "--speed", "30", "--log",
                 str(raw / "good.blf")]) == 0
    (raw / "junk.asc").write_text("not a log\n")
    capsys.readouterr()
    out = tmp_path / "decoded"
    assert main(["decode", str(raw), "--out", str(out), "--no-track"]) == 0
    text = capsys.readouterr().out
    assert "2 logs: 1 accepted" in text and "quarantined raw/junk.asc: no data frames in the log" in text
    manifest_before = (out / "manifest.parquet").read_bytes()
    # --strict fails and leaves the previous dataset untouched
    assert main(["decode", str(raw), "--out", str(out), "--no-track", "--strict"]) == 2
    assert "--strict" in capsys.readouterr().err
    assert (out / "manifest.parquet").read_bytes() == manifest_before
    assert main(["decode", str(raw), "--out", str(out), "--no-track", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["counts"]["logs"] == 2 and got["counts"]["quarantined"] == 1
    assert {log["path"]: log["status"] for log in got["logs"]}["raw/junk.asc"] == "quarantined"
    assert main(["decode", str(raw / "junk.asc"), "--out", str(tmp_path / "none"), "--no-track"]) == 2
    assert "no usable log" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()


def test_report_prints_each_stop_and_draws_it(tmp_path, capsys):
    log = tmp_path / "stop.log"
    assert main(["simulate", "--scenario", "split_friction_straight", "--speed", "40", "--controller", "no_control",
                 "--log", str(log)]) == 0
    capsys.readouterr()
    assert main(["report", str(log), "--plot", str(tmp_path / "stop.png"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    (stop,) = rep["applications"]
    assert stop["lockup"] and stop["deviation_deg"] > 10 and 0.5 < stop["stopping_efficiency"] < 1.0
    assert (tmp_path / "stop.png").read_bytes()[:4] == b"\x89PNG"


def test_readme_blocks_are_refreshed_from_the_files_they_name(tmp_path):
    from pipeline.readme import update_readme

    (tmp_path / "t.md").write_text("| a |\n|---|\n| 1 |\n")
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- generated:t.md -->\nold table\n<!-- /generated -->\nend\n")
    assert main(["readme", "--readme", str(readme), "--root", str(tmp_path)]) == 0
    assert readme.read_text() == "intro\n<!-- generated:t.md -->\n| a |\n|---|\n| 1 |\n<!-- /generated -->\nend\n"
    assert update_readme(readme, tmp_path) == ["t.md"]  # idempotent
    readme.write_text("<!-- generated:missing.md -->\n<!-- /generated -->\n")
    assert main(["readme", "--readme", str(readme), "--root", str(tmp_path)]) == 2
    readme.write_text("no blocks\n")
    assert main(["readme", "--readme", str(readme), "--root", str(tmp_path)]) == 2


HEAVY = ("torch", "mlflow", "numba", "matplotlib", "pandas")


def _imported(code: str) -> list[str]:
    """The heavy packages in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    probe = f"import sys\n{code}\nprint(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    return [m for m in out.stdout.strip().split(",") if m]


def test_the_parser_imports_no_heavy_package():
    """``reinvbc --help`` and ``reinvbc <cmd> --help`` build the parser only: no torch, MLflow, numba,
    matplotlib or pandas (the start-up itself is measured by ``bench/startup.py``, not timed here)."""
    assert _imported("import pipeline.cli; pipeline.cli.build_parser()") == []


def test_decode_and_report_import_mlflow_only_to_track_and_matplotlib_only_to_plot():
    # pandas they use: the dataset's manifest, and python-can's MF4 reader (asammdf) on ``import can``
    assert set(_imported("import pipeline.stages.decode, pipeline.canbus.report, pipeline.config, "
                              "pipeline.sim.params")) <= {"pandas"}


VW_SPEEDS_AND_BRAKE = {
    "vehicle": "vw_mqb_minimal",
    "vehicle_params": {"steering_ratio": 15.0, "wheelbase_m": 2.63},
    "channels": {
        "v": {"message": "ESP_21", "signal": "ESP_v_Signal", "unit": "km/h"},
        **{f"w_{w}": {"message": "ESP_19", "signal": f"ESP_{s}_Radgeschw_02", "unit": "km/h"}
           for w, s in (("fl", "VL"), ("fr", "VR"), ("rl", "HL"), ("rr", "HR"))},
        # a brake switch for f_brake: the driver-braking bit as 0 or 500 N
        "f_brake": {"message": "ESP_05", "signal": "ESP_Fahrer_bremst", "unit": "as_is", "factor": 500.0},
    },
}


def test_report_of_a_car_with_only_speeds_and_a_brake_switch(tmp_path, capsys, fixtures_dir):
    """A car that logs v, the four wheel speeds and a brake switch (real VW MQB DBC) gets its report and its plot:
    the deviation and the pressure traces are left out and named; the map's vehicle_params are used."""
    import yaml

    smap = tmp_path / "vw_signals.yaml"
    smap.write_text(yaml.safe_dump({"dbc": str(fixtures_dir / "dbc" / "vw_mqb.dbc"), **VW_SPEEDS_AND_BRAKE}))
    log, png = tmp_path / "vw.blf", tmp_path / "vw.png"
    assert main(["simulate", "--scenario", "high_adhesion_straight", "--speed", "40", "--controller", "abs",
                 "--log", str(log), "--signals", str(smap)]) == 0
    capsys.readouterr()
    assert main(["report", str(log), "--signals", str(smap), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "not in the signal map: yaw_rate, steer, p_fl, p_fr, p_rl, p_rr" in text
    assert "deviation n/a" in text and "lock-up no" in text
    assert "not computed: deviation_deg, peak_yaw_error, lateral_offset_m (no yaw_rate, steer)" in text
    assert "plot drawn without p_fl, p_fr, p_rl, p_rr (not in this log)" in text
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["report", str(log), "--signals", str(smap), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    (stop,) = rep["applications"]
    assert stop["stopped"] and stop["lockup"] is False and 5 < stop["distance_m"] < 12
    assert set(stop["not_computed"]) == {"deviation_deg", "peak_yaw_error", "lateral_offset_m"}
    assert rep["vehicle_params"] == {"steering_ratio": 15.0, "wheelbase_m": 2.63, "assumed": [],
                                     "source": {"steering_ratio": "signal map", "wheelbase_m": "signal map"}}


def test_report_names_a_bad_vehicle_params_entry(tmp_path, capsys, fixtures_dir):
    import yaml

    smap = tmp_path / "vw_signals.yaml"
    smap.write_text(yaml.safe_dump({"dbc": str(fixtures_dir / "dbc" / "vw_mqb.dbc"), **VW_SPEEDS_AND_BRAKE,
                                    "vehicle_params": {"wheelbase": 2.6}}))
    assert main(["report", str(tmp_path / "none.blf"), "--signals", str(smap)]) == 2
    err = capsys.readouterr().err
    assert "vehicle_params: expected a mapping with steering_ratio, wheelbase_m" in err and len(err.splitlines()) == 1
    typo = {k: v for k, v in VW_SPEEDS_AND_BRAKE.items() if k != "vehicle_params"}
    smap.write_text(yaml.safe_dump({"dbc": str(fixtures_dir / "dbc" / "vw_mqb.dbc"), **typo,
                                    "vehicle_param": {"wheelbase_m": 2.6}}))  # no silent fall-back to the test car
    assert main(["report", str(tmp_path / "none.blf"), "--signals", str(smap)]) == 2
    err = capsys.readouterr().err
    assert "unknown top-level key(s) vehicle_param; known: dbc, vehicle, vehicle_params" in err
    assert len(err.splitlines()) == 1


def test_report_says_why_a_log_has_no_stop_and_reports_stops_whatever_decode_segment_says(tmp_path, capsys):
    log, png = tmp_path / "stop.blf", tmp_path / "stop.png"
    assert main(["simulate", "--scenario", "high_adhesion_straight", "--speed", "30", "--log", str(log)]) == 0
    high, whole = tmp_path / "high.yaml", tmp_path / "whole.yaml"
    high.write_text("decode:\n  brake_on_n: 1900.0\n")
    whole.write_text("decode:\n  segment: whole\n")
    capsys.readouterr()
    assert main(["report", str(log), "--params", str(high), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "no stop in this log: " in text and "brake_on_n=1900" in text and "no plot written" in text
    assert not png.exists()
    assert main(["report", str(log), "--params", str(whole), "--json"]) == 0
    (stop,) = json.loads(capsys.readouterr().out)["applications"]
    assert stop["stopped"] and stop["not_computed"] == {}


def test_collect_prints_a_short_table_and_json_on_request(tmp_path, mlflow_home, capsys):
    params = tmp_path / "params.yaml"
    params.write_text("collect:\n  campaign: t\n  controllers: [abs]\n  scenarios: [high_adhesion_straight]\n"
                      "  runs_per_cell: 2\n  val_runs_per_cell: 1\n  pre_roll_s: [0.4, 0.5]\n")
    argv = ["collect", "--params", str(params), "--out", str(tmp_path / "raw"), "--metrics", str(tmp_path / "m.json")]
    assert main(argv) == 0
    out = capsys.readouterr().out.splitlines()
    assert re.fullmatch(rf"campaign t: 2 runs \(1 train, 1 validation\), \d+ frames -> {tmp_path / 'raw' / 't'}",
                        out[0]), out[0]
    row = next(ln for ln in out if ln.split()[:2] == ["abs", "high"])
    assert re.fullmatch(r"\s+abs\s+high\s+\d+\.\d\d m\s+\d\.\d\d deg\s+0%", row), row
    assert len(out) == 5 and str(tmp_path / "m.json") in out[-1]
    assert main([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_runs"] == 2
