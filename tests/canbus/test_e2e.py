import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pipeline.canbus.e2e import crc8_j1850, crc8_j1850_rows, frame_checksum, protect


def test_crc8_sae_j1850_check_value():
    assert crc8_j1850(b"123456789") == 0x4B  # the catalogued check value of CRC-8/SAE-J1850
    assert crc8_j1850(b"") == 0x00


@given(st.lists(st.binary(min_size=7, max_size=7), min_size=1, max_size=50))
def test_vectorised_crc_equals_the_scalar_one(rows):
    mat = np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(len(rows), 7)
    assert crc8_j1850_rows(mat).tolist() == [crc8_j1850(r) for r in rows]


def test_protected_frames_verify_and_any_corruption_fails(testcar):
    db, smap = testcar
    msg = db.get_message_by_name("WHEEL_SPEED_FRONT")
    it = smap.integrity["WHEEL_SPEED_FRONT"]
    data = protect(msg, it.checksum, bytearray(msg.encode({"WhlSpd_FL": 40.0, "WhlSpd_FR": 39.5, "WhlSpdF_Qf": 0,
                                                          it.counter: 5, it.checksum: 0})))
    assert data[7] == frame_checksum(msg, it.checksum, data)
    for byte in range(7):
        bad = bytearray(data)
        bad[byte] ^= 0x01
        assert bad[7] != frame_checksum(msg, it.checksum, bad)
    # the same payload on another ID fails too (the data ID is covered)
    other = db.get_message_by_name("WHEEL_SPEED_REAR")
    assert frame_checksum(other, "WhlSpdR_Checksum", data) != data[7]
