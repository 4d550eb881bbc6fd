import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.canbus.corpus import deterministic_split
from pipeline.canbus.resample import brake_applications, grid, hold, segments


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
    apps, partial, standing = brake_applications(f, v, pre_roll=25, post_roll=10)
    assert partial == [(250, 300)] and standing == 0
    assert [(a.start, a.onset, a.stop, a.end) for a in apps] == [(25, 50, 120, 131), (295, 320, 357, 368)]


def test_a_brake_switch_pressed_again_inside_the_post_roll_stays_in_its_episode():
    # on, standstill, off, on again 2 samples later (a flickering switch): the re-press used to open a second
    # "application" starting after its own onset (start 14 > onset 6) -> negative onset offset, IndexError
    f = np.array([500.0] * 4 + [0.0] * 2 + [500.0] * 14)
    v = np.array([20.0, 10.0, 5.0] + [0.0] * 17)
    apps, partial, standing = brake_applications(f, v, pre_roll=25, post_roll=10)
    assert partial == [] and standing == 0
    assert [(a.start, a.onset, a.stop, a.end) for a in apps] == [(0, 0, 3, 14)]


def test_presses_at_standstill_are_counted_apart_and_a_tap_may_sit_in_the_pre_roll():
    n = 200
    f, v = np.zeros(n), np.full(n, 40.0)
    f[10:20] = 100.0  # a tap, released 20 samples before the onset: a partial press inside the pre-roll
    f[40:100] = 500.0
    v[40:80] = np.linspace(40, 0.5, 40)
    v[80:] = 0.0
    f[120:140] = f[160:170] = 500.0  # parked, pressed twice
    apps, partial, standing = brake_applications(f, v, pre_roll=35, post_roll=10)
    assert [(a.start, a.onset, a.stop) for a in apps] == [(5, 40, 79)] and partial == [(10, 20)] and standing == 2
    assert f[apps[0].start:apps[0].onset].max() > 30.0  # the pre-roll holds the tap: measure from a.onset


# A brake signal: runs of a pedal force (a switch's 0/500 N, any force, NaN for a stale sample), and a speed:
# runs of driving, creeping and standstill (and stale samples).
_runs = st.lists(st.tuples(st.sampled_from([0.0, 500.0, 20.0, np.nan]) | st.floats(0, 1000), st.integers(1, 30)),
                 min_size=1, max_size=30)
_speeds = st.lists(st.tuples(st.sampled_from([0.0, 0.5, 3.0, 40.0, np.nan]), st.integers(1, 30)), min_size=1,
                   max_size=30)


def _expand(runs: list[tuple[float, int]], n: int) -> np.ndarray:
    x = np.concatenate([np.full(k, val) for val, k in runs])
    return np.resize(x, n)


@settings(max_examples=300, deadline=None)
@given(_runs, _speeds, st.integers(1, 400), st.integers(0, 40), st.integers(0, 40))
def test_cutting_never_crashes_and_never_overlaps(f_runs, v_runs, n, pre_roll, post_roll):
    f, v = _expand(f_runs, n), _expand(v_runs, n)
    apps, partial, standing = brake_applications(f, v, pre_roll=pre_roll, post_roll=post_roll)
    assert standing >= 0
    for on, off in partial:  # pressed moving, released (or the log ended) before standstill
        assert f[on] > 30.0 and on < off <= n and not (np.nan_to_num(v[on:off], nan=np.inf) < 1.0).any()
    for a in apps:
        assert 0 <= a.start <= a.onset <= a.stop < a.end <= n, a
        assert a.onset - a.start <= pre_roll and a.end - a.stop - 1 <= post_roll
        assert f[a.onset] > 30.0 and v[a.stop] < 1.0 and not v[a.onset] < 1.0  # pressed moving, braked to a stop
        # the pre-roll need not be below brake_on_n: it may hold an earlier tap (a partial press) or a bounce
    assert all(b.start >= a.end for a, b in zip(apps, apps[1:], strict=False))


def test_segments_are_the_fresh_runs_long_enough():
    valid = np.array([1, 1, 1, 0, 1, 1, 1, 1, 0, 0, 1], dtype=bool)
    got = [(a.start, a.onset, a.stop, a.end, a.kind) for a in segments(valid, 3)]
    assert got == [(0, 0, 2, 3, "segment"), (4, 4, 7, 8, "segment")]
    assert segments(np.zeros(5, bool), 1) == [] and len(segments(np.ones(5, bool), 0)) == 1


def test_split_without_run_sheet_is_deterministic_and_near_its_share():
    splits = [deterministic_split(f"{i:064x}", 0, 1 / 6) for i in range(3000)]
    assert splits == [deterministic_split(f"{i:064x}", 0, 1 / 6) for i in range(3000)]
    assert np.mean([s == "val" for s in splits]) == pytest.approx(1 / 6, abs=0.03)
