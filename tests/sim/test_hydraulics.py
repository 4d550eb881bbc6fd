import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.contract import Valve
from pipeline.sim.hydraulics import HydraulicsParams, master_pressure_target, pressure_step

H = HydraulicsParams()
DT = 0.001


def _step(p, pm, mode):
    return pressure_step(p, pm, int(mode), H.k_normal, H.k_increase, H.k_decrease, H.p0, DT)


def test_master_cylinder_has_preload_gain_and_run_out():
    assert master_pressure_target(H.mc_preload, H.mc_gain, H.mc_preload, H.mc_max) == 0.0
    assert master_pressure_target(420.0, H.mc_gain, H.mc_preload, H.mc_max) == pytest.approx(16.0)
    assert master_pressure_target(2000.0, H.mc_gain, H.mc_preload, H.mc_max) == H.mc_max


@settings(max_examples=200, deadline=None)
@given(p0=st.floats(0, 25), pm=st.floats(0, 20), modes=st.lists(st.integers(0, 3), min_size=1, max_size=400))
def test_pressure_invariants_under_any_valve_sequence(p0, pm, modes):
    p = p0
    for m in modes:
        new = _step(p, pm, m)
        assert new >= 0.0
        if m == Valve.HOLD:
            assert new == p
        if m == Valve.INCREASE:
            assert new >= p and (new <= pm + 1e-12 or new == p)  # never above master (nor rises if above)
        if m == Valve.DECREASE:
            assert new <= p
        if m == Valve.NO_CONTROL:
            assert min(p, pm) - 1e-12 <= new <= max(p, pm) + 1e-12  # towards master, never across
        p = new


def test_rates_are_orifice_like_and_ordered():
    def time_to(target, p, pm, mode):
        t = 0.0
        while (p < target) if mode != Valve.DECREASE else (p > target):
            p = _step(p, pm, mode)
            t += DT
            assert t < 5.0
        return t

    t_normal = time_to(10.0, 0.0, 18.0, Valve.NO_CONTROL)
    t_incr = time_to(10.0, 0.0, 18.0, Valve.INCREASE)
    t_dump = time_to(1.0, 10.0, 18.0, Valve.DECREASE)
    assert 0.03 < t_normal < 0.2  # with the master already at 18 MPa: 10 MPa in tens of ms
    assert t_incr > 3 * t_normal  # the ABS inlet builds slower than normal mode
    assert t_dump < 0.5
    # orifice flow: the rate grows with the pressure difference
    r_small = _step(0.0, 2.0, Valve.NO_CONTROL) - 0.0
    r_large = _step(0.0, 18.0, Valve.NO_CONTROL) - 0.0
    expected = (18 / np.sqrt(18 + H.p0)) / (2 / np.sqrt(2 + H.p0))  # ~ sqrt(18 / 2) = 3
    assert r_large / r_small == pytest.approx(expected, rel=1e-6)
