"""The live frame checks (real cantools + the real DBC) and the watchdog's state machine."""

import can
import numpy as np
import pytest
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion

from pipeline.canbus.dbc import load_dbc
from pipeline.canbus.e2e import Integrity, Protection
from pipeline.canbus.encode import MessagePlan
from pipeline.canbus.signalmap import ChannelSource, SignalMap
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS
from pipeline.deploy.frames import MODE_SAFE, MODE_SIGNAL, CommandEncoder, LiveDecoder
from pipeline.deploy.watchdog import ACTIVE, SAFE_MODE, Watchdog
from tests.conftest import DBC


def _frame(plan, n, frame, t):
    return can.Message(timestamp=t, arbitration_id=plan.msg.frame_id, data=bytes(plan.encode(n, frame, np.full(4, 3))),
                       is_extended_id=False)


@pytest.fixture
def wheels(testcar):
    db, smap = testcar
    return MessagePlan(db, smap, "WHEEL_SPEED_FRONT"), LiveDecoder(db, smap, OBS_CHANNELS)


def test_accepted_frames_update_their_channels_with_arrival_time(wheels):
    plan, dec = wheels
    frame = np.zeros(18)
    frame[OBS_CHANNELS.index("w_fl")], frame[OBS_CHANNELS.index("w_fr")] = 38.25, 12.5
    assert dec.feed(_frame(plan, 0, frame, 0.01))
    i = OBS_CHANNELS.index("w_fl")
    assert dec.values[i] == pytest.approx(38.25) and dec.values[i + 1] == pytest.approx(12.5)
    assert dec.times[i] == 0.01 and np.isinf(dec.times[OBS_CHANNELS.index("v")])
    assert dec.take_faults() == [] and not dec.feed(can.Message(arbitration_id=0x7FF, data=b"\0",
                                                                is_extended_id=False))  # unknown: ignored


def test_bad_checksum_counter_and_length_are_rejected(wheels):
    plan, dec = wheels
    frame = np.zeros(18)
    frame[OBS_CHANNELS.index("w_fl")] = 20.0
    assert dec.feed(_frame(plan, 0, frame, 0.0))
    bad = bytearray(plan.encode(1, frame * 2, np.full(4, 3)))
    plan.corrupt(bad)
    assert not dec.feed(can.Message(timestamp=0.01, arbitration_id=plan.msg.frame_id, data=bytes(bad),
                                    is_extended_id=False))
    assert dec.values[OBS_CHANNELS.index("w_fl")] == pytest.approx(20.0)  # the rejected frame's values not taken
    assert not dec.feed(_frame(plan, 0, frame, 0.02))  # counter repeated (0 -> 0)
    assert dec.feed(_frame(plan, 3, frame, 0.03))  # two frames lost: tolerated
    assert not dec.feed(_frame(plan, 9, frame, 0.04))  # 3 -> 9: too many lost
    assert not dec.feed(can.Message(timestamp=0.05, arbitration_id=plan.msg.frame_id, data=b"\0" * 3,
                                    is_extended_id=False))
    faults = dec.take_faults()
    assert [f.split(": ")[1].split(" ")[0] for f in faults] == ["checksum", "counter", "counter", "length"]
    assert dec.take_faults() == []


def test_implausible_value_becomes_nan(testcar):
    db, smap = testcar
    plan, dec = MessagePlan(db, smap, "GROUND_SPEED"), LiveDecoder(db, smap, OBS_CHANNELS)
    frame = np.zeros(18)
    frame[OBS_CHANNELS.index("v")] = 1e9  # saturates at 655.35 km/h, the not-available value
    assert dec.feed(_frame(plan, 0, frame, 0.0))
    assert np.isnan(dec.values[OBS_CHANNELS.index("v")])


def test_command_frame_round_trips_through_the_hcu_decoder(testcar):
    db, smap = testcar
    enc, hcu = CommandEncoder(db, smap), LiveDecoder(db, smap, ACTION_CHANNELS, extra=(MODE_SIGNAL,))
    for n, codes in enumerate(([0, 1, 2, 3], [3, 3, 3, 3], [2, 2, 0, 1])):
        f = enc.frame(np.array(codes), MODE_SAFE if n == 1 else 1, 0.02 * n)
        assert f.arbitration_id == db.get_message_by_name("HCU_VALVE_CMD").frame_id
        assert hcu.feed(f) and hcu.values.tolist() == codes
        assert hcu.extra[MODE_SIGNAL] == (MODE_SAFE if n == 1 else 1)
    assert hcu.take_faults() == []


def _honda_like(extended: bool, counter_scale: float = 1.0) -> tuple[Database, SignalMap, Protection]:
    """A speed message in Honda's layout: a 2-bit rolling counter (modulo 4) and a 4-bit nibble checksum in the last
    byte; the counter's physical value is ``counter_scale`` times its raw field (a DBC may scale it)."""
    sigs = [Signal("SPEED", 0, 16, conversion=BaseConversion.factory(scale=0.01), unit="km/h"),
            Signal("COUNTER", 61, 2, "big_endian", conversion=BaseConversion.factory(scale=counter_scale)),
            Signal("CHECKSUM", 59, 4, "big_endian")]
    msg = Message(0x18DAB0F1 if extended else 0x1FA, "WHL", 8, sigs, is_extended_frame=extended)
    integ = Integrity("WHL", "COUNTER", "CHECKSUM", "honda_nibble")
    smap = SignalMap("honda_like", None, {"v": ChannelSource("v", "WHL", ("SPEED",), "km/h")}, {"WHL": integ})
    return Database(messages=[msg]), smap, Protection(msg, integ)


def _honda_frame(db: Database, prot: Protection, raw_counter: int, v: float, extended: bool) -> can.Message:
    msg = db.get_message_by_name("WHL")
    scale = msg.get_signal_by_name("COUNTER").scale
    data = prot.protect(bytearray(msg.encode({"SPEED": v, "COUNTER": raw_counter * scale, "CHECKSUM": 0})))
    return can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=extended)


def test_the_live_counter_is_the_raw_field_as_in_the_offline_decoder():
    """``Protection.counters`` reads the field's raw bits (``canbus/decode.py`` checks those); a DBC scaling the
    counter (x2 here) must not turn one lost frame into a fault, nor name scaled values in one."""
    db, smap, prot = _honda_like(False, counter_scale=2.0)
    dec = LiveDecoder(db, smap, ("v",))
    assert [dec.feed(_honda_frame(db, prot, n, 30.0, False)) for n in (0, 1, 3, 3)] == [True, True, True, False]
    assert dec.take_faults() == ["WHL: counter 3 -> 3"]


def test_a_2_bit_counter_may_skip_one_lost_frame_but_never_step_back():
    """Modulo 4, a step of 3 is the frame before the last one again (a step back), not two lost frames: the live
    decoder takes steps of 1 and 2 only (``frames.max_counter_step``; 1 to 3 for a 4-bit counter)."""
    db, smap, prot = _honda_like(False)
    dec = LiveDecoder(db, smap, ("v",))
    fed = [dec.feed(_honda_frame(db, prot, n % 4, 30.0 + n, False)) for n in (0, 1, 3, 2, 3, 0)]
    assert fed == [True, True, True, False, True, True]  # 1 -> 3 skips one frame; 3 -> 2 steps back
    assert dec.take_faults() == ["WHL: counter 3 -> 2"] and dec.values[0] == pytest.approx(30.0)  # the last: 0


def test_frames_are_told_apart_by_their_extended_id_flag(testcar):
    """As the log reader keys them (``EXT_FLAG``): an extended frame with the number of a standard message is
    another message (ignored), and a message the DBC declares extended is taken from extended frames only."""
    db, smap = testcar
    plan, dec = MessagePlan(db, smap, "WHEEL_SPEED_FRONT"), LiveDecoder(db, smap, OBS_CHANNELS)
    frame = np.zeros(18)
    frame[OBS_CHANNELS.index("w_fl")] = 20.0
    data = bytes(plan.encode(0, frame, np.full(4, 3)))
    assert not dec.feed(can.Message(arbitration_id=plan.msg.frame_id, data=data, is_extended_id=True))
    assert np.isnan(dec.values[OBS_CHANNELS.index("w_fl")]) and dec.take_faults() == []
    assert dec.feed(can.Message(arbitration_id=plan.msg.frame_id, data=data, is_extended_id=False))
    db29, smap29, prot = _honda_like(True)
    dec29 = LiveDecoder(db29, smap29, ("v",))
    assert not dec29.feed(_honda_frame(db29, prot, 0, 30.0, extended=False))
    assert dec29.feed(_honda_frame(db29, prot, 1, 30.0, extended=True)) and dec29.values[0] == pytest.approx(30.0)


def test_a_command_message_with_an_extended_id_is_sent_and_taken_as_one(testcar):
    _, smap = testcar
    db = load_dbc(DBC)  # a copy of its own: the command message made a 29-bit one
    db.get_message_by_name("HCU_VALVE_CMD").is_extended_frame = True
    db.refresh()
    enc, hcu = CommandEncoder(db, smap), LiveDecoder(db, smap, ACTION_CHANNELS)
    f = enc.frame(np.array([0, 1, 2, 3]), 1, 0.0)
    assert f.is_extended_id and hcu.feed(f) and hcu.values.tolist() == [0, 1, 2, 3]


def test_a_combined_signed_inverted_channel_is_converted_as_the_signal_map_says():
    """The live decoder converts through ``ChannelSource.to_channel``, the offline decoder's conversion: the coarse
    angle plus its fraction, the sign from its own signal, ``invert`` and ``offset`` (rad) last."""
    sigs = [Signal("ANGLE", 0, 8, conversion=BaseConversion.factory(scale=1.5)),
            Signal("FRACTION", 8, 4, conversion=BaseConversion.factory(scale=0.1)), Signal("SIGN", 12, 1)]
    db = Database(messages=[Message(0x25, "STEER", 2, sigs)])
    src = ChannelSource("steer", "STEER", ("ANGLE", "FRACTION"), "deg", offset=0.01, sign_signal="SIGN",
                        invert=True)
    dec = LiveDecoder(db, SignalMap("steer_only", None, {"steer": src}), ("steer",))
    data = db.get_message_by_name("STEER").encode({"ANGLE": 9.0, "FRACTION": 0.3, "SIGN": 1})
    assert dec.feed(can.Message(arbitration_id=0x25, data=data, is_extended_id=False))
    assert dec.values[0] == pytest.approx(np.deg2rad(9.3) + 0.01)  # -(9 + 0.3) deg by its sign, inverted, offset


def test_watchdog_starts_safe_falls_back_at_once_and_recovers_after_n_good_cycles():
    w = Watchdog(recover_cycles=3)
    assert [w.step(k, k * 0.02, []) for k in range(4)] == [SAFE_MODE, SAFE_MODE, ACTIVE, ACTIVE]
    assert w.step(4, 0.08, ["stale: v"]) == SAFE_MODE  # the same cycle
    assert [w.step(k, 0.0, []) for k in range(5, 8)] == [SAFE_MODE, SAFE_MODE, ACTIVE]
    assert w.step(8, 0.16, ["x"]) == SAFE_MODE and w.step(9, 0.18, []) == SAFE_MODE
    assert w.step(10, 0.2, ["y"]) == SAFE_MODE  # a fault restarts the count
    assert [e["mode"] for e in w.events] == [SAFE_MODE, ACTIVE, SAFE_MODE, ACTIVE, SAFE_MODE]
    assert w.events[2] == {"cycle": 4, "t": 0.08, "mode": SAFE_MODE, "reasons": ["stale: v"]}
    with pytest.raises(ValueError):
        Watchdog(recover_cycles=0)
