import json
import subprocess
import sys

import pytest

from pipeline.cli import main


def test_help_lists_stages_and_tools(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for word in ("collect", "simulate", "params", "dvc repro"):
        assert word in out


def test_simulate_prints_metrics_and_writes_a_log_and_a_plot(tmp_path, capsys):
    log, png = tmp_path / "run.asc", tmp_path / "run.png"
    assert main(["simulate", "--scenario", "low_adhesion_straight", "--speed", "40", "--controller", "abs",
                 "--log", str(log), "--plot", str(png), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["stopped"] and not m["lockup"] and 10 < m["distance_m"] < 25
    assert log.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    sheet = json.loads((tmp_path / "run.asc.json").read_text())
    assert sheet["controller"] == "abs" and sheet["scenario"] == "low_adhesion_straight"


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
