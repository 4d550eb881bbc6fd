import numpy as np
import pytest

from pipeline.canbus.corpus import deterministic_split
from pipeline.canbus.resample import brake_applications, grid, hold


def test_hold_never_looks_into_the_future_and_expires():
    ts = np.array([0.000, 0.010, 0.020, 0.100])
    vals = np.array([1.0, 2.0, 3.0, 4.0])
    at = np.array([-0.01, 0.0, 0.015, 0.02, 0.049, 0.051, 0.1])
    got = hold(ts, vals, at, max_age=0.03)
    assert np.allclose(got, [np.nan, 1.0, 2.0, 3.0, 3.0, np.nan, 4.0], equal_nan=True)
    # strictly before: the command sent at 0.02 is not in effect at 0.02 - epsilon
    assert np.allclose(hold(ts, vals, np.array([0.02, 0.0201]), 0.03, before=True), [2.0, 3.0])


def test_grid_is_uniform_50_hz():
    g = grid(10.0, 10.5)
    assert len(g) == 26 and np.allclose(np.diff(g), 0.02)


def test_brake_applications_find_each_stop_with_pre_and_post_roll():
    n = 400
    f = np.zeros(n)
    v = np.full(n, 40.0)
    f[50:150] = 400.0   # stop 1: standstill at 120
    v[50:120] = np.linspace(40, 2, 70)
    v[120:200] = 0.0
    v[200:] = 30.0      # drive off
    f[250:300] = 300.0  # slowing down only: no standstill
    v[250:300] = np.linspace(30, 10, 50)
    v[300:] = 10.0
    f[320:390] = 500.0  # stop 2
    v[320:360] = np.linspace(10, 0.5, 40)
    v[360:] = 0.0
    apps, partial = brake_applications(f, v, pre_roll=25, post_roll=10)
    assert partial == 1
    assert [(a.start, a.onset, a.stop, a.end) for a in apps] == [(25, 50, 120, 131), (295, 320, 357, 368)]


def test_split_without_run_sheet_is_deterministic_and_near_its_share():
    splits = [deterministic_split(f"{i:064x}", 0, 1 / 6) for i in range(3000)]
    assert splits == [deterministic_split(f"{i:064x}", 0, 1 / 6) for i in range(3000)]
    assert np.mean([s == "val" for s in splits]) == pytest.approx(1 / 6, abs=0.03)
