"""Software in the loop on a python-can virtual bus: the bundle's controller brakes the simulated car as the
in-process evaluation does; every injected fault ends in the safe mode with the car stopping without lock-up."""

import json

import can
import numpy as np
import pytest

from pipeline.canbus.build import decode_context
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS
from pipeline.deploy.anchor import UnverifiedBundleWarning
from pipeline.deploy.bundle import write_bundle
from pipeline.deploy.frames import COMMAND_MESSAGE, MODE_ACTIVE, MODE_SIGNAL, LiveDecoder
from pipeline.deploy.sil import Fault, run_sil
from pipeline.policy.act import PolicyController
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode
from tests.conftest import DBC, SIGNALS
from tests.deploy.conftest import fixed_choice_policy

# The stated tolerance, SIL vs in-process: the in-process evaluation hands the controller each 10 ms sample at its
# instant; over the bus a channel arrives with its message's phase and only once sent (up to 20 ms older; the
# pedals every 20 ms), so a closed loop runs up to a cycle late: a slip-band rule stops ~6 % longer on wet basalt
# (measured: +1.6 to +6.4 % on the three straights; the trained default policy -3.8 to +3.0 %). Distance within
# 8 %, deviation within 2 deg or 20 % (a car that spins on split friction amplifies any difference), the same
# lock-up verdict.
DISTANCE_RTOL, DEVIATION_ATOL, DEVIATION_RTOL = 0.08, 2.0, 0.2


@pytest.mark.parametrize("scenario", IN_DISTRIBUTION)
def test_sil_run_equals_the_in_process_evaluation(bundle, policy, scenario):
    spec = make_episode(scenario, 40.0, seed=21000)
    ref = run_episodes([spec], PolicyController(policy)).metrics(0)
    res = run_sil(bundle, spec)
    m = res["metrics"]
    assert m["distance_m"] == pytest.approx(ref.distance_m, rel=DISTANCE_RTOL)
    assert abs(m["deviation_deg"] - ref.deviation_deg) <= max(DEVIATION_ATOL, DEVIATION_RTOL * ref.deviation_deg)
    assert m["lockup"] == ref.lockup
    c = res["controller"]
    # start-up: the first frames reach cycle 1, then h = 20 good cycles fill the window with fresh samples
    assert c["events"][1]["mode"] == "active" and c["events"][1]["t"] == pytest.approx(0.4)
    assert c["safe_mode_cycles"] == 20 and res["hcu_safe_mode_s"] == pytest.approx(0.4)
    assert res["hcu_safe_mode_from_s"] is None  # no safe mode after start-up


def _replay(log, bundle) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Per cycle of a controller's BLF log: the observation it had decoded from the frames received before its
    command (float32, contract order), the command's codes and its ``ValveCmd_Mode``."""
    db, smap, _, _ = decode_context(str(bundle / DBC.name), str(bundle / SIGNALS.name))
    sensors, hcu = LiveDecoder(db, smap, OBS_CHANNELS), LiveDecoder(db, smap, ACTION_CHANNELS, extra=(MODE_SIGNAL,))
    command_id, out = db.get_message_by_name(COMMAND_MESSAGE).frame_id, []
    for frame in can.BLFReader(str(log)):
        if frame.arbitration_id != command_id:
            sensors.feed(frame)
            continue
        assert hcu.feed(frame)
        out.append((sensors.values.astype(np.float32), hcu.values.astype(np.int64), int(hcu.extra[MODE_SIGNAL])))
    return out


def test_a_slip_yaw_bundle_on_the_car_integrates_the_heading_error_as_the_policy_controller(tmp_path, states):
    """The default profile's bundle: ``slip_yaw`` decisions, the yaw guard firming up with the heading error since
    brake onset, which the onboard controller integrates and feeds to the export. Split friction at 55 km/h, the
    left wheels at slip target 0.14, the right at 0.06: the car turns by ~1.3 deg, into the guard's heading band.
    On the observations the controller received, every code it sent equals ``PolicyController``'s (the torch
    policy with its own heading integrator), on cycles where the heading error changes the codes too; and the run
    brakes as the in-process evaluation does, within the SIL tolerances above."""
    pol = fixed_choice_policy((3, 1, 3, 1))
    bundle = tmp_path / "b"
    m = write_bundle(pol, bundle, states, DBC, SIGNALS, {})
    assert not pol.heading and "heading" in m["inputs"]  # only the yaw guard takes it
    spec = make_episode("split_friction_straight", 55.0, seed=21000)
    with pytest.warns(UnverifiedBundleWarning, match="names no registered model"):  # written here, not registered
        res = run_sil(bundle, spec, log=tmp_path / "ctl.blf", unverified=True)
    ref = PolicyController(pol)
    ref.reset(np.zeros(1))
    active = heading_matters = 0
    for obs, sent, mode in _replay(tmp_path / "ctl.blf", bundle):
        if ref.window is None and not np.all(np.isfinite(obs)):
            continue  # the controller starts its window and heading error at the first complete observation
        codes = ref.act(obs[None])[0]
        if mode == MODE_ACTIVE:
            active += 1
            assert np.array_equal(sent, codes), f"cycle {active}: sent {sent}, PolicyController {codes}"
            heading_matters += not np.array_equal(pol.act(ref.window)[0], codes)  # the guard without psi
    assert active == res["controller"]["active_cycles"] > 100 and heading_matters >= 5
    truth = run_episodes([spec], PolicyController(pol)).metrics(0)
    got = res["metrics"]
    assert got["distance_m"] == pytest.approx(truth.distance_m, rel=DISTANCE_RTOL)
    assert abs(got["deviation_deg"] - truth.deviation_deg) <= max(DEVIATION_ATOL, DEVIATION_RTOL * truth.deviation_deg)
    assert got["lockup"] == truth.lockup


FAULTS = [
    (Fault("drop", 0.5, messages=("WHEEL_SPEED_FRONT",)), "stale: w_fl, w_fr"),
    (Fault("checksum", 0.5, messages=("WHEEL_SPEED_REAR",)), "WHEEL_SPEED_REAR: checksum"),
    (Fault("nan", 0.5), "implausible: v"),
    (Fault("silence", 0.5), "stale: w_fl, w_fr, w_rl, w_rr"),
    (Fault("overrun", 0.5), "previous cycle overran its budget"),
    (Fault("controller_dead", 0.5), None),
]


@pytest.mark.parametrize(("fault", "reason"), FAULTS, ids=[f.kind for f, _ in FAULTS])
@pytest.mark.parametrize("scenario", ["high_adhesion_straight", "split_friction_straight"])
def test_each_fault_ends_in_the_safe_mode_and_the_car_stops_without_lockup(bundle, fault, reason, scenario):
    res = run_sil(bundle, make_episode(scenario, 40.0, seed=3), (fault,))
    m, events = res["metrics"], res["controller"]["events"]
    assert res["ends_in_safe_mode"] and not m["lockup"] and m["deviation_deg"] < 1.5
    assert m["stop_time_s"] < 4.0  # it stopped: ABS braking, not a released brake
    if reason:  # the controller saw it within one cycle of the fault being visible, and stayed safe
        last = events[-1]
        assert last["mode"] == "safe_mode" and any(r.startswith(reason) for r in last["reasons"])
        assert 0.5 <= last["t"] <= 0.5 + 0.045 + 0.02
        assert res["hcu_safe_mode_from_s"] == pytest.approx(last["t"], abs=0.021)  # the HCU's ABS took over
    else:  # the controller is gone: the HCU's own command timeout took over
        assert events[-1]["mode"] == "active" and res["hcu_safe_mode_s"] > 1.0


def test_the_controller_logs_what_it_received_and_sent(bundle, tmp_path):
    log = tmp_path / "ctl.blf"
    res = run_sil(bundle, make_episode("high_adhesion_straight", 40.0, seed=1), (Fault("drop", 1.0, 1.1),), log=log)
    frames = list(can.BLFReader(str(log)))
    sent = [f for f in frames if f.arbitration_id == 0xF0]
    assert len(sent) == res["controller"]["cycles"] and len(frames) > 10 * len(sent)
    events = json.loads(log.with_name("ctl.blf.events.json").read_text())
    modes = [e["mode"] for e in events["events"]]
    assert modes == ["safe_mode", "active", "safe_mode", "active"]  # start-up, recovered, dropped, recovered
    assert events["events"][3]["t"] == pytest.approx(events["events"][2]["t"] + 0.1 + 0.02 * 20, abs=0.07)
    assert not list(tmp_path.glob(".partial*"))


@pytest.mark.slow
def test_real_time_sil_controller_in_its_own_thread(bundle):
    """On the wall clock the controller runs a cycle every 20 ms for the whole stop and takes control after
    start-up. A cycle the machine cannot finish in time (a loaded 2-core box: p99 8-14 ms here, with spikes) sends
    it to the safe mode until 20 good cycles: then the reasons must be timing ones, and the HCU's ABS stops the car
    anyway; without such an event the policy keeps control to the end."""
    res = run_sil(bundle, make_episode("high_adhesion_straight", 40.0, seed=1), realtime=True)
    c = res["controller"]
    assert c["cycles"] > 100 and res["metrics"]["stop_time_s"] < 4.0
    start, *later = c["events"]
    assert start["reasons"] == ["start-up"] and later and later[0]["mode"] == "active"
    timing = [e for e in later if e["mode"] == "safe_mode"]
    for e in timing:
        assert all(r == "previous cycle overran its budget" or r.startswith("stale: ") for r in e["reasons"]), e
    if timing:
        assert c["active_cycles"] >= 20
    else:  # active from the cycle it took control to the last
        assert c["active_cycles"] == c["cycles"] - later[0]["cycle"] > 50


class NanRuntime:
    """A runtime whose outputs are not numbers (a corrupted model): the controller must not send them."""

    kind = "nan"
    takes_heading = False

    def logits(self, window, heading=None):
        return np.full((len(window), 4, 4), np.nan, dtype=np.float32)


def test_an_invalid_policy_output_is_never_sent(bundle):
    from pipeline.deploy import sil

    real = sil.OnboardController

    class Broken(real):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.runtime = NanRuntime()

    sil.OnboardController = Broken
    try:
        res = run_sil(bundle, make_episode("high_adhesion_straight", 40.0, seed=4))
    finally:
        sil.OnboardController = real
    c = res["controller"]
    assert c["active_cycles"] == 0 and res["ends_in_safe_mode"] and not res["metrics"]["lockup"]


def test_frames_from_a_bus_named_with_digits_are_logged(bundle, tmp_path):
    """python-can reads a channel number out of a bus name (``sil-1234567``); BLF channels are 16-bit."""
    from pipeline.deploy.onboard import OnboardController

    bus = can.Bus(interface="virtual", channel="digits-test")
    try:
        ctl = OnboardController(bundle, bus, log=tmp_path / "d.blf")
        ctl._log(can.Message(arbitration_id=0xA0, data=bytes(8), channel="sil-1234567", is_extended_id=False))
        ctl.close()
    finally:
        bus.shutdown()
    assert [m.arbitration_id for m in can.BLFReader(str(tmp_path / "d.blf"))] == [0xA0]


def test_the_hcu_stays_on_its_abs_from_a_safe_mode_frame_when_the_controller_then_goes_quiet(bundle):
    # the controller sees the implausible speed and sends Mode 2, then dies before its 2-cycle command timeout
    res = run_sil(bundle, make_episode("high_adhesion_straight", 40.0, seed=5),
                  (Fault("nan", 0.5), Fault("controller_dead", 0.56)))
    fb = res["hcu_safe_mode_cycles"]
    start = int(round(res["hcu_safe_mode_from_s"] / 0.02))
    assert 0.5 <= res["hcu_safe_mode_from_s"] <= 0.56
    assert fb[start:].all()  # no cycle between the safe-mode frame and the timeout back on the stale codes
    assert not res["metrics"]["lockup"]


def test_the_controller_log_is_closed_when_the_run_fails(bundle, tmp_path, monkeypatch):
    from pipeline.deploy import sil

    real = sil.run_episodes

    def failing(specs, rig, sim):  # the simulator fails in its 31st cycle
        act = rig.act

        def failing_act(obs):
            if rig.k == 30:
                raise RuntimeError("simulator failed")
            return act(obs)

        rig.act = failing_act
        return real(specs, rig, sim=sim)

    monkeypatch.setattr(sil, "run_episodes", failing)
    log = tmp_path / "ctl.blf"
    with pytest.raises(RuntimeError, match="simulator failed"):
        run_sil(bundle, make_episode("high_adhesion_straight", 40.0, seed=1), log=log)
    sent = [f for f in can.BLFReader(str(log)) if f.arbitration_id == 0xF0]
    assert len(sent) == 30  # complete up to the failure, under its final name
    assert log.with_name("ctl.blf.events.json").exists() and not list(tmp_path.glob(".*"))
