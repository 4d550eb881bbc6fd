"""Braking metrics of a record that lacks some channels, and the brake-onset threshold."""

import numpy as np
import pytest

from pipeline.metrics import braking_metrics, not_computed

DT = 0.02


def stop(lock_rl: bool = False):
    """A straight 40 km/h stop at 8 m/s^2 braked from t = 0.5 s; optionally the rear-left wheel locked."""
    t = np.arange(0, 3.0, DT)
    v = np.clip(40 - 8 * 3.6 * np.maximum(t - 0.5, 0), 0, None)
    f = np.where(t >= 0.5, 200.0, 0.0)
    w = np.repeat(v[:, None], 4, axis=1)
    if lock_rl:
        w[t > 0.6, 2] = 0.0
    return t, v, f, w


def test_missing_yaw_and_steering_leave_the_deviation_out_and_name_it():
    t, v, f, w = stop()
    m = braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68)
    assert m.stopped and m.distance_m == pytest.approx((40 / 3.6) ** 2 / 16, rel=0.05)
    assert np.isnan(m.deviation_deg) and np.isnan(m.peak_yaw_error) and np.isnan(m.lateral_offset_m)
    assert m.lockup is False and m.lock_time_s == 0.0
    assert not_computed(m, {"t", "v", "f_brake", "w_fl", "w_fr", "w_rl", "w_rr"}) == {
        "deviation_deg": "no yaw_rate, steer", "peak_yaw_error": "no yaw_rate, steer",
        "lateral_offset_m": "no yaw_rate, steer"}


def test_a_missing_wheel_makes_lockup_unknown_unless_a_logged_wheel_locked():
    t, v, f, w = stop()
    w[:, 3] = np.nan  # rr not logged
    zeros = np.zeros_like(t)
    m = braking_metrics(t, v, zeros, zeros, f, w, steering_ratio=15.5, wheelbase_m=2.68)
    assert m.lockup is None and m.lock_time_s == 0.0 and np.isnan(m.lock_time_per_wheel_s[3])
    assert m.deviation_deg == 0.0
    assert not_computed(m, {"v", "f_brake", "yaw_rate", "steer", "w_fl", "w_fr", "w_rl"}) == {
        "lockup": "no w_rr", "lock_time_per_wheel_s": "no w_rr"}
    m = braking_metrics(t, v, None, None, f, None, steering_ratio=15.5, wheelbase_m=2.68)
    assert m.lockup is None and np.isnan(m.lock_time_per_wheel_s).all() and np.isnan(m.lock_time_s)
    assert not_computed(m, {"v", "f_brake"})["lock_time_s"] == "no w_fl, w_fr, w_rl, w_rr"


def test_the_total_lock_time_sums_the_logged_wheels_when_one_is_missing():
    # lock-up True from a logged wheel used to come with a NaN total (the unlogged wheel's NaN in the sum)
    t, v, f, w = stop(lock_rl=True)
    w[:, 3] = np.nan
    m = braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68)
    assert m.lockup is True and m.lock_time_per_wheel_s[2] > 0.5 and np.isnan(m.lock_time_per_wheel_s[3])
    assert m.lock_time_s == pytest.approx(m.lock_time_per_wheel_s[2])
    assert "lockup" not in not_computed(m, {"v", "f_brake", "w_fl", "w_fr", "w_rl"})


def test_the_callers_onset_measures_the_stop_past_a_tap_in_the_pre_roll():
    # 100 N at samples 10-30 (a tap, released), 500 N from 40, standstill at 80: the stop is 0.8 s, not 1.4 s
    t = np.arange(100) * DT
    f = np.zeros(100)
    f[10:31], f[40:] = 100.0, 500.0
    v = np.clip(40.0 * (80 - np.arange(100)) / 40, 0, 40.0)  # 40 km/h until 40, linear to 0 at 80
    w = np.repeat(v[:, None], 4, axis=1)
    first = braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68)
    own = braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68, onset_index=40)
    cruise, brake = 40 / 3.6 * 0.6, 40 / 3.6 * 0.8 / 2  # m: 0.6 s at 40 km/h, 0.8 s of linear deceleration
    assert first.stop_time_s == pytest.approx(1.4) and first.distance_m == pytest.approx(cruise + brake, abs=0.05)
    assert own.stop_time_s == pytest.approx(0.8) and own.distance_m == pytest.approx(brake, abs=0.05)
    assert own.v0_kmh == 40.0
    with pytest.raises(ValueError, match="onset_index 100 outside the record of 100 samples"):
        braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68, onset_index=100)


def test_brake_onset_follows_the_threshold_given():
    t, v, f, w = stop()
    f = np.where(t >= 0.3, 20.0, 0.0) + np.where(t >= 0.5, 180.0, 0.0)  # 20 N of pedal before the real onset
    low = braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68, on_n=10.0)
    high = braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68, on_n=30.0)
    assert low.stop_time_s == pytest.approx(high.stop_time_s + 0.2)
    with pytest.raises(ValueError, match="never exceeds 500"):
        braking_metrics(t, v, None, None, f, w, steering_ratio=15.5, wheelbase_m=2.68, on_n=500.0)
