"""Integrity schemes: CRC-8 J1850 (test car), CRC-8/AUTOSAR on real VW MQB frames, Toyota's byte sum, Honda's
nibble sum, XOR; counters of other widths; clear errors for entries that cannot work."""

import numpy as np
import pytest
from cantools.database.can import Message, Signal
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.canbus.checksums import J1850_POLY, crc8_autosar, crc8_j1850, crc8_rows
from pipeline.canbus.dbc import load_dbc
from pipeline.canbus.e2e import Integrity, Protection, counter_jumps, integrity_problems
from tests.canbus.mqb_vectors import MQB_DATA_IDS, MQB_FRAMES
from tests.conftest import FIXTURES

VW_DBC = FIXTURES / "dbc" / "vw_mqb.dbc"


def _rows(frames: list[bytes]) -> np.ndarray:
    return np.frombuffer(b"".join(frames), dtype=np.uint8).reshape(len(frames), -1)


@pytest.fixture(scope="module")
def vw():
    if not VW_DBC.is_file():
        pytest.skip(f"shared fixtures not found at {FIXTURES}")
    return load_dbc(VW_DBC)


def test_crc8_check_values():
    assert crc8_j1850(b"123456789") == 0x4B  # the catalogued check values of CRC-8/SAE-J1850 and CRC-8/AUTOSAR
    assert crc8_autosar(b"123456789") == 0xDF
    assert crc8_j1850(b"") == 0x00


@settings(deadline=None)  # a busy 2-core runner takes longer than hypothesis's 200 ms for one example
@given(st.lists(st.binary(min_size=7, max_size=7), min_size=1, max_size=50))
def test_vectorised_crc_equals_the_scalar_one(rows):
    assert crc8_rows(_rows(rows), J1850_POLY).tolist() == [crc8_j1850(r) for r in rows]


def test_protected_frames_verify_and_any_corruption_fails(testcar):
    db, smap = testcar
    msg = db.get_message_by_name("WHEEL_SPEED_FRONT")
    it = smap.integrity["WHEEL_SPEED_FRONT"]
    prot = Protection(msg, it)
    data = prot.protect(bytearray(msg.encode({"WhlSpd_FL": 40.0, "WhlSpd_FR": 39.5, "WhlSpdF_Qf": 0,
                                              it.counter: 5, it.checksum: 0})))
    covered = bytes(data[:7]) + bytes([msg.frame_id & 0xFF])  # today's scheme: payload then the ID's low byte
    assert data[7] == crc8_j1850(covered) and prot.frame_ok(bytes(data))
    for byte in range(7):
        bad = bytearray(data)
        bad[byte] ^= 0x01
        assert not prot.frame_ok(bytes(bad))
    # the same payload on another ID fails too (the data ID is covered)
    other = db.get_message_by_name("WHEEL_SPEED_REAR")
    assert not Protection(other, smap.integrity["WHEEL_SPEED_REAR"]).frame_ok(bytes(data))


@pytest.mark.parametrize("name", sorted(MQB_FRAMES))
def test_real_vw_mqb_frames_verify_with_crc8_autosar_and_fail_with_j1850(vw, name):
    msg = vw.get_message_by_name(name)
    did = MQB_DATA_IDS[name]
    autosar = Integrity(name, "COUNTER", "CHECKSUM", "crc8_autosar", tuple(did) if isinstance(did, list) else did)
    assert integrity_problems(autosar, msg) == []
    data = _rows(MQB_FRAMES[name])
    prot = Protection(msg, autosar)
    assert prot.counters(data).tolist() == list(range(16))  # one frame per counter value
    assert prot.verify(data).all()
    assert not Protection(msg, Integrity(name, "COUNTER", "CHECKSUM")).verify(data).any()  # crc8_j1850
    # protect() writes exactly the recorded checksum into a payload with the checksum zeroed
    for frame in MQB_FRAMES[name]:
        assert bytes(prot.protect(bytearray(b"\x00" + frame[1:]))) == frame
    if isinstance(did, list):  # a single data ID for all counter values fails where the table differs
        assert not Protection(msg, Integrity(name, "COUNTER", "CHECKSUM", "crc8_autosar", did[0])).verify(
            data)[1:].any()


def test_toyota_speed_frames_carry_the_byte_sum(toyota):
    db, smap = toyota
    msg = db.get_message_by_name("SPEED")
    rng = np.random.default_rng(0)
    payloads = rng.integers(0, 256, (50, 8), dtype=np.uint8)
    payloads[:, 7] = (8 + 0xB4 + payloads[:, :7].astype(int).sum(axis=1)) & 0xFF  # opendbc's toyota_checksum
    prot = Protection(msg, smap.integrity["SPEED"])
    assert prot.verify(payloads).all()
    speed = bytearray(msg.encode({"ENCODER": 3, "SPEED": 87.65, "CHECKSUM": 0}))
    assert prot.protect(speed)[7] == (8 + 0xB4 + sum(speed[:7])) & 0xFF
    bad = payloads.copy()
    bad[::5, 3] ^= 0x10
    assert (~prot.verify(bad)).sum() == 10
    j1850 = Integrity("SPEED", None, "CHECKSUM", "crc8_j1850")
    assert not Protection(msg, j1850).verify(payloads).all()


def _honda_reference(address: int, d: bytes) -> int:
    # opendbc/car/honda/hondacan.py:honda_checksum (commaai/opendbc, MIT, Copyright (c) 2020 Comma.ai, Inc.)
    s, extended, addr = 0, address > 0x7FF, address
    while addr:
        s += addr & 0xF
        addr >>= 4
    for i in range(len(d)):
        x = d[i]
        if i == len(d) - 1:
            x >>= 4
        s += (x & 0xF) + (x >> 4)
    s = 8 - s
    if extended:
        s += 3
    return s & 0xF


def _honda_message(frame_id: int, extended: bool) -> Message:
    # Honda's layout: 2-bit counter and 4-bit checksum in the last byte (no Honda DBC loads in cantools)
    sigs = [Signal("COUNTER", 61, 2, "big_endian"), Signal("CHECKSUM", 59, 4, "big_endian")]
    return Message(frame_id, "HONDA_MSG", 8, sigs, is_extended_frame=extended)


@pytest.mark.parametrize("frame_id,extended", [(0x1FA, False), (0x18DAB0F1, True)])
@settings(deadline=None)
@given(payloads=st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=30))
def test_honda_nibble_equals_the_reference_on_raw_bytes(frame_id, extended, payloads):
    msg = _honda_message(frame_id, extended)
    prot = Protection(msg, Integrity("HONDA_MSG", "COUNTER", "CHECKSUM", "honda_nibble"))
    assert prot.expected(_rows(payloads)).tolist() == [_honda_reference(frame_id, p) for p in payloads]
    assert prot.modulo == 4  # 2-bit counter
    framed = [bytes(prot.protect(bytearray(p))) for p in payloads]
    assert prot.verify(_rows(framed)).all() and all(f[:7] == p[:7] for f, p in zip(framed, payloads, strict=True))


def test_xor8_covers_the_payload_without_the_checksum_byte():
    msg = Message(0x1A0, "PQ_MSG", 8, [Signal("CHECKSUM", 0, 8), Signal("COUNTER", 8, 4)])
    prot = Protection(msg, Integrity("PQ_MSG", "COUNTER", "CHECKSUM", "xor8"))
    frame = bytes(prot.protect(bytearray(b"\x00\x31\x22\x00\x40\x00\x00\x01")))
    assert frame[0] == 0x31 ^ 0x22 ^ 0x40 ^ 0x01 and prot.frame_ok(frame)


def test_counters_wrap_at_their_width(toyota, vw):
    db, _ = toyota
    lka = db.get_message_by_name("STEERING_LKA")  # 6-bit counter
    prot = Protection(lka, Integrity("STEERING_LKA", "COUNTER", "CHECKSUM", "toyota_sum8"))
    assert prot.modulo == 64
    ctr = np.arange(100) % 64
    assert not counter_jumps(ctr, prot.modulo).any()
    assert counter_jumps(np.arange(100) % 16, prot.modulo).sum() == 6  # a 4-bit wrap is a jump for a 6-bit counter
    assert Protection(lka, Integrity("STEERING_LKA", "COUNTER", None, counter_modulo=16)).modulo == 16
    assert Protection(vw.get_message_by_name("ESP_21"), Integrity("ESP_21", "COUNTER", None)).modulo == 16


def test_entries_that_cannot_work_give_one_line_errors(toyota, vw):
    db, _ = toyota
    esp21 = vw.get_message_by_name("ESP_21")
    cases = [
        (esp21, Integrity("ESP_21", "COUNTER", "CHECKSUM", "md5"), "unknown algorithm 'md5'; known: crc8_j1850"),
        (esp21, Integrity("ESP_21", "COUNTER", "CHECKSUM", "crc8_autosar"), "crc8_autosar needs data_id"),
        (esp21, Integrity("ESP_21", "COUNTER", "CHECKSUM", "crc8_autosar", (1, 2, 3)), "needs 16 values"),
        (_honda_message(0x1FA, False), Integrity("HONDA_MSG", "COUNTER", "CHECKSUM", "crc8_j1850"),
         "crc8_j1850 needs an 8-bit byte-aligned checksum field"),
        (esp21, Integrity("ESP_21", "COUNTER", "CRC", "crc8_j1850"), "signal 'CRC' not in the message"),
        (db.get_message_by_name("SPEED"), Integrity("SPEED", None, "CHECKSUM", "toyota_sum8", data_id=3),
         "toyota_sum8 takes no data_id"),
        (esp21, Integrity("ESP_21", "COUNTER", None, counter_modulo=32), "does not fit the 4-bit counter"),
    ]
    for msg, integ, text in cases:
        problems = integrity_problems(integ, msg)
        assert len(problems) == 1 and text in problems[0] and "\n" not in problems[0], (integ, problems)
        with pytest.raises(ValueError, match=text[:20]):
            Protection(msg, integ)
