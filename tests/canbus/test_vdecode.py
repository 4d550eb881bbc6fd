"""The vectorised decoder against cantools, on random payloads for every signal of every DBC we know."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.canbus.dbc import load_dbc
from pipeline.canbus.vdecode import MessageDecoder
from tests.conftest import DBC, FIXTURES

DBCS = [DBC] + ([FIXTURES / "dbc" / "vw_mqb.dbc", FIXTURES / "dbc" / "abs.dbc"] if FIXTURES.is_dir() else [])
MESSAGES = [(p.name, m) for p in DBCS for m in load_dbc(p).messages]


@pytest.mark.parametrize("name,message", MESSAGES, ids=[f"{n}:{m.name}" for n, m in MESSAGES])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_vectorised_decode_equals_cantools(name, message, data):
    rows = data.draw(st.lists(st.binary(min_size=message.length, max_size=message.length), min_size=1,
                              max_size=8))
    mat = np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(len(rows), message.length)
    ours = MessageDecoder(message).decode(mat)
    for i, row in enumerate(rows):
        try:
            ref = message.decode(row, decode_choices=False, scaling=True)
        except Exception:  # cantools rejects e.g. a multiplexer value the DBC does not list
            continue
        for sig, want in ref.items():
            got = ours[sig][i]
            if isinstance(want, float) and np.isnan(want):
                assert np.isnan(got)
            else:
                assert got == pytest.approx(float(want), rel=1e-12, abs=1e-9), sig
        for sig, vals in ours.items():  # signals of unselected multiplexer pages are NaN
            if sig not in ref:
                assert np.isnan(vals[i]), sig


def test_fd_payloads_and_long_big_endian_signals():
    import cantools

    db = cantools.database.load_string(
        'VERSION ""\nBS_:\nBU_: A\n'
        "BO_ 1 FD: 64 A\n SG_ Le : 500|12@1- (0.5,-3) [-1000|1000] \"\" A\n"
        " SG_ Be : 300|40@0+ (1,0) [0|1e12] \"\" A\n SG_ Wide : 64|64@1+ (1,0) [0|1e20] \"\" A\n", strict=False)
    msg = db.get_message_by_name("FD")
    rng = np.random.default_rng(1)
    mat = rng.integers(0, 256, (20, 64), dtype=np.uint8)
    ours = MessageDecoder(msg).decode(mat)
    for i in range(20):
        ref = msg.decode(bytes(mat[i]), decode_choices=False)
        for k, v in ref.items():
            assert ours[k][i] == pytest.approx(float(v), rel=1e-12)
