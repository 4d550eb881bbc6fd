"""The live frame checks (real cantools + the real DBC) and the watchdog's state machine."""

import can
import numpy as np
import pytest

from pipeline.canbus.encode import MessagePlan
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS
from pipeline.deploy.frames import MODE_FALLBACK, MODE_SIGNAL, CommandEncoder, LiveDecoder
from pipeline.deploy.watchdog import ACTIVE, FALLBACK, Watchdog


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
    assert dec.take_faults() == [] and not dec.feed(can.Message(arbitration_id=0x7FF, data=b"\0"))  # unknown: ignored


def test_bad_checksum_counter_and_length_are_rejected(wheels):
    plan, dec = wheels
    frame = np.zeros(18)
    frame[OBS_CHANNELS.index("w_fl")] = 20.0
    assert dec.feed(_frame(plan, 0, frame, 0.0))
    bad = bytearray(plan.encode(1, frame * 2, np.full(4, 3)))
    plan.corrupt(bad)
    assert not dec.feed(can.Message(timestamp=0.01, arbitration_id=plan.msg.frame_id, data=bytes(bad)))
    assert dec.values[OBS_CHANNELS.index("w_fl")] == pytest.approx(20.0)  # the rejected frame's values not taken
    assert not dec.feed(_frame(plan, 0, frame, 0.02))  # counter repeated (0 -> 0)
    assert dec.feed(_frame(plan, 3, frame, 0.03))  # two frames lost: tolerated
    assert not dec.feed(_frame(plan, 9, frame, 0.04))  # 3 -> 9: too many lost
    assert not dec.feed(can.Message(timestamp=0.05, arbitration_id=plan.msg.frame_id, data=b"\0" * 3))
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
        f = enc.frame(np.array(codes), MODE_FALLBACK if n == 1 else 1, 0.02 * n)
        assert f.arbitration_id == db.get_message_by_name("HCU_VALVE_CMD").frame_id
        assert hcu.feed(f) and hcu.values.tolist() == codes
        assert hcu.extra[MODE_SIGNAL] == (MODE_FALLBACK if n == 1 else 1)
    assert hcu.take_faults() == []


def test_watchdog_starts_safe_falls_back_at_once_and_recovers_after_n_good_cycles():
    w = Watchdog(recover_cycles=3)
    assert [w.step(k, k * 0.02, []) for k in range(4)] == [FALLBACK, FALLBACK, ACTIVE, ACTIVE]
    assert w.step(4, 0.08, ["stale: v"]) == FALLBACK  # the same cycle
    assert [w.step(k, 0.0, []) for k in range(5, 8)] == [FALLBACK, FALLBACK, ACTIVE]
    assert w.step(8, 0.16, ["x"]) == FALLBACK and w.step(9, 0.18, []) == FALLBACK
    assert w.step(10, 0.2, ["y"]) == FALLBACK  # a fault restarts the count
    assert [e["mode"] for e in w.events] == [FALLBACK, ACTIVE, FALLBACK, ACTIVE, FALLBACK]
    assert w.events[2] == {"cycle": 4, "t": 0.08, "mode": FALLBACK, "reasons": ["stale: v"]}
    with pytest.raises(ValueError):
        Watchdog(recover_cycles=0)
