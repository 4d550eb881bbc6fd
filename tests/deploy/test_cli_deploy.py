"""`reinvbc sil` and `reinvbc control` from the command line, on python-can virtual buses."""

import json

import can

from pipeline.cli import main


def test_sil_command_reports_the_stop_and_the_safe_mode(bundle, capsys):
    assert main(["sil", "--bundle", str(bundle), "--scenario", "low_adhesion_straight", "--fault",
                 "checksum:0.5::WHEEL_SPEED_REAR"]) == 0
    out = capsys.readouterr().out
    assert "over the bus" in out and "lock-up no" in out and "-> fallback: WHEEL_SPEED_REAR: checksum" in out
    assert main(["sil", "--bundle", str(bundle), "--fault", "meteor:1"]) == 2


def test_control_on_a_silent_bus_stays_safe_and_logs_its_commands(bundle, tmp_path, capsys):
    log = tmp_path / "ctl.blf"
    listener = can.Bus(interface="virtual", channel="cli-test")
    try:
        assert main(["control", "--bundle", str(bundle), "--interface", "virtual", "--channel", "cli-test",
                     "--duration", "0.2", "--log", str(log)]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["cycles"] == 10 and summary["active_cycles"] == 0  # no sensor frames: never the policy
        got = [listener.recv(timeout=1.0) for _ in range(10)]
    finally:
        listener.shutdown()
    assert all(m is not None and m.arbitration_id == 0xF0 for m in got)
    assert [m.data[0] for m in got] == [0xFF] * 10  # code 3 on all four wheels
    assert len(list(can.BLFReader(str(log)))) == 10
