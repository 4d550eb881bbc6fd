"""`reinvbc sil` and `reinvbc control` from the command line, on python-can virtual buses; `control` on a
SocketCAN device that is not there."""

import json

import can

from pipeline.cli import main


def test_sil_command_reports_the_stop_and_the_safe_mode(bundle, capsys):
    assert main(["sil", "--bundle", str(bundle), "--scenario", "low_adhesion_straight", "--fault",
                 "checksum:0.5::WHEEL_SPEED_REAR"]) == 0
    out = capsys.readouterr().out
    assert "over the bus" in out and "lock-up no" in out and "-> safe mode: WHEEL_SPEED_REAR: checksum" in out
    assert "fallback" not in out and "the HCU braked with its ABS for" in out
    assert main(["sil", "--bundle", str(bundle), "--fault", "meteor:1"]) == 2


def test_control_on_a_silent_bus_stays_safe_and_logs_its_commands(bundle, tmp_path, capsys):
    log = tmp_path / "ctl.blf"
    listener = can.Bus(interface="virtual", channel="cli-test")
    try:
        assert main(["control", "--bundle", str(bundle), "--interface", "virtual", "--channel", "cli-test",
                     "--duration", "0.2", "--log", str(log), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["cycles"] == 10 and summary["active_cycles"] == 0  # no sensor frames: never the policy
        assert summary["safe_mode_cycles"] == 10 and summary["frames_received"] == 0
        got = [listener.recv(timeout=1.0) for _ in range(10)]
    finally:
        listener.shutdown()
    assert all(m is not None and m.arbitration_id == 0xF0 for m in got)
    assert [m.data[0] for m in got] == [0xFF] * 10  # code 3 on all four wheels
    assert len(list(can.BLFReader(str(log)))) == 10


def test_control_says_it_waits_and_that_no_frame_arrived(bundle, capsys):
    assert main(["control", "--bundle", str(bundle), "--interface", "virtual", "--channel", "cli-quiet",
                 "--duration", "0.5"]) == 0
    cap = capsys.readouterr()
    assert "listening on virtual:cli-quiet, waiting for sensor frames" in cap.err
    assert "0 frames received" in cap.out and "no frame arrived" in cap.out
    assert "safe mode 25 cycles" in cap.out and "-> safe mode: start-up" in cap.out and "fallback" not in cap.out
    assert not cap.out.lstrip().startswith("{")  # a summary to read; --json for the dict


def test_control_counts_the_frames_it_receives(bundle, capsys):
    """A bus that carries frames (here another node's, sent while the controller listens) is not called silent."""
    import threading

    other, stop = can.Bus(interface="virtual", channel="cli-busy"), threading.Event()

    def chatter() -> None:
        while not stop.wait(0.01):
            other.send(can.Message(arbitration_id=0x123, data=b"\x01"))

    thread = threading.Thread(target=chatter, daemon=True)
    thread.start()
    try:
        assert main(["control", "--bundle", str(bundle), "--interface", "virtual", "--channel", "cli-busy",
                     "--duration", "0.3"]) == 0
    finally:
        stop.set()
        thread.join()
        other.shutdown()
    out = capsys.readouterr().out
    received = int(out.split(" frames received")[0].rsplit(" ", 1)[1])
    assert received > 5 and "no frame arrived" not in out


def test_control_without_a_can_device_is_one_line_that_says_what_to_set_up(tmp_path, capsys):
    """This machine has no vcan device (and may have no SocketCAN at all): one line, no traceback. The bus is
    opened before the bundle is read, so no bundle is needed to see it."""
    rc = main(["control", "--bundle", str(tmp_path / "none"), "--interface", "socketcan", "--channel", "rvbcnone0"])
    err = capsys.readouterr().err
    assert rc != 0 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith("reinvbc control: error: cannot open socketcan channel 'rvbcnone0'")
    assert "sudo modprobe vcan && sudo ip link add dev rvbcnone0 type vcan" in err and "--interface virtual" in err
    assert main(["control", "--bundle", str(tmp_path / "none"), "--interface", "no-such-bus"]) == 2
    err = capsys.readouterr().err
    assert "cannot open the no-such-bus bus" in err and len(err.strip().splitlines()) == 1
