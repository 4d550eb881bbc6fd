"""What one decision means: valve codes (paper) or slip targets turned into valve codes by the window's inner
loop (``pipeline/policy/decisions.py``), on hand-made windows and on the simulated car."""

import math

import numpy as np
import pytest
import torch

from pipeline.contract import DT_CONTROL, OBS_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS, Valve
from pipeline.policy.act import FixedChoices, PolicyController
from pipeline.policy.decisions import (
    HEADING_FIRM_DEG,
    SELECT_LOW,
    SELECT_LOW_MARGIN_MPA,
    YAW_RATE_TOL,
    YAW_WINDOW_TOL,
    check_kind,
    slip_codes,
    valve_codes,
)
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode

I_V = OBS_CHANNELS.index("v")
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]
I_P = [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS]
MID = 2  #: slip target 0.10
CAR = (15.5, 2.68)  #: the test car's steering ratio and wheelbase (m)


def _window(slips, pressures=(5.0, 5.0, 5.0, 5.0), v=30.0, h=4):
    """A window whose last len(slips) steps have the given per-wheel slips (earlier steps repeat the first)."""
    x = torch.zeros(1, h, len(OBS_CHANNELS))
    x[..., I_V] = v
    rows = [slips[0]] * (h - len(slips)) + list(slips)
    for t, s in enumerate(rows):
        x[0, t, I_W] = v * (1.0 - torch.tensor(s, dtype=torch.float32))
    x[..., I_P] = torch.tensor(pressures, dtype=torch.float32)
    return x


def test_valve_decisions_are_the_codes_themselves():
    choice = torch.tensor([[0, 1, 2, 3]])
    assert torch.equal(valve_codes("valve", _window([(0.0,) * 4]), choice, *CAR), choice)
    with pytest.raises(ValueError, match="unknown decision kind 'codes'; known: valve, slip, slip_yaw"):
        check_kind("codes")


def test_slip_target_decreases_a_slipping_wheel_holds_in_band_and_builds_below():
    ch = torch.full((1, 4), MID)
    locked = slip_codes(_window([(0.9, 0.12, 0.0, 0.0)]), ch)[0]
    # fl far above 0.10 + band: dump; fr inside the band: hold; the rear wheels at 0, never controlled: the
    # driver (code 3) on both
    assert locked[0] == Valve.DECREASE and locked[1] == Valve.HOLD
    assert locked[2] == Valve.NO_CONTROL and locked[3] == Valve.NO_CONTROL


def test_the_driver_builds_an_axle_only_while_both_its_wheels_follow_him():
    """One more code-3 cycle (~4 MPa) on one front wheel than on the other kicked the car round at 100 km/h
    (bench/RESULTS.md): once one wheel of an axle leaves the driver's build-up, its partner is built by the inlet
    valve too; the other axle is not affected."""
    ch = torch.full((1, 4), MID)
    codes = slip_codes(_window([(0.0, 0.0, 0.07, 0.0)]), ch)[0]
    assert codes[2] == Valve.INCREASE and codes[3] == Valve.INCREASE  # rl below its target, out of the build-up
    assert codes[0] == Valve.NO_CONTROL and codes[1] == Valve.NO_CONTROL


def test_after_a_pressure_dump_the_wheel_is_rebuilt_slowly_not_by_the_driver():
    """Code 3 after a dump would put the master pressure back in one cycle and relock (bench/RESULTS.md)."""
    ch = torch.full((1, 4), MID)
    w = _window([(0.0,) * 4])
    w[0, -2, I_P] = 8.0  # the pressure fell from 8 to 5 MPa within the window: a dump
    assert (slip_codes(w, ch)[0] == Valve.INCREASE).all()


def test_the_driver_builds_only_at_the_start_of_a_stop():
    """Code 3 only while the window still shows the pedal before the stop: 0.4 s into braking a wheel below its
    target is rebuilt by the inlet valve, however long ago its last dump left the window."""
    ch = torch.full((1, 4), MID)
    w = _building(_window([(0.02,) * 4]))
    w[0, 1:, OBS_CHANNELS.index("f_brake")] = 500.0
    assert (slip_codes(w, ch)[0] == Valve.NO_CONTROL).all()
    w[0, 0, OBS_CHANNELS.index("f_brake")] = 500.0
    assert (slip_codes(w, ch)[0] == Valve.INCREASE).all()


def _building(w, mpa_per_step=1.0):
    """``w`` with every wheel's pressure rising by ``mpa_per_step`` each step: the driver's build-up (code 3)."""
    w[..., I_P] = mpa_per_step * (1.0 + torch.arange(w.shape[1], dtype=torch.float32))[None, :, None]
    return w


def test_a_wheel_the_loop_has_held_is_not_handed_back_to_the_driver():
    """Measured (bench/RESULTS.md): a policy held its low-friction wheel at 2.8 MPa for 0.1 s at slip 0.06, then
    chose the 0.14 target; the window's oldest sample was still before the stop, so the driver's build-up (code 3)
    came back, put 5.5 MPa on the wheel and locked it. A braking step whose pressure did not move (a hold, within
    the sensor's noise) means the wheel is in control: from then on it is rebuilt by the inlet valve."""
    top = torch.full((1, 4), 3)  # target 0.14: at slip 0.04 every wheel is below its fast-build slip
    w = _building(_window([(0.04,) * 4]))
    w[0, 1:, OBS_CHANNELS.index("f_brake")] = 500.0
    assert (slip_codes(w, top)[0] == Valve.NO_CONTROL).all()  # building all along: the driver's build-up
    w[0, 2:, I_P] = w[0, 1, I_P] + 0.05  # then held for two steps (0.05 MPa: sensor noise)
    assert (slip_codes(w, top)[0] == Valve.INCREASE).all()
    w[0, :2, OBS_CHANNELS.index("f_brake")] = 0.0  # flat only before the pedal, building since: no hold
    w[0, :, I_P] = torch.tensor([0.0, 0.0, 1.0, 2.0])[:, None]
    assert (slip_codes(w, top)[0] == Valve.NO_CONTROL).all()


def test_the_driver_stops_building_once_the_wheel_slips_faster():
    """In the initial build-up a wheel whose slip rose by more than FAST_RATE in one step gets the inlet valve, not
    one more code-3 cycle (~4 MPa: enough to lock a wet-basalt wheel), even below the fast-build slip."""
    ch = torch.full((1, 4), MID)
    steady, rising = _window([(0.02,) * 4]), _window([(0.005,) * 4, (0.02,) * 4])
    assert (slip_codes(steady, ch)[0] == Valve.NO_CONTROL).all()
    assert (slip_codes(rising, ch)[0] == Valve.INCREASE).all()


def test_the_slip_extrapolation_releases_before_the_threshold():
    ch = torch.full((1, 4), MID)
    rising = _window([(0.08,) * 4, (0.13,) * 4])  # 0.13 now, 0.18 next step: above 0.10 + 0.05
    steady = _window([(0.13,) * 4, (0.13,) * 4])
    assert (slip_codes(rising, ch)[0] == Valve.DECREASE).all()
    assert (slip_codes(steady, ch)[0] == Valve.HOLD).all()


def test_select_low_caps_a_wheel_at_its_axle_partners_pressure():
    slips = [(0.09, 0.09, 0.09, 0.09)]
    ch = torch.tensor([[SELECT_LOW, MID, MID, SELECT_LOW]])
    w = _window(slips, pressures=(6.0, 5.8, 4.0, 4.0 + 2 * SELECT_LOW_MARGIN_MPA))
    codes = slip_codes(w, ch)[0]
    assert codes[0] == Valve.HOLD  # above fr by less than the margin: no more pressure, no release
    assert codes[1] == Valve.HOLD  # fr tracks 0.10: 0.09 is inside its hold band
    assert codes[3] == Valve.DECREASE  # rr more than the margin above rl
    below = slip_codes(_window(slips, pressures=(5.0, 6.0, 4.0, 4.0)), ch)[0]
    assert below[0] == Valve.HOLD == slip_codes(_window(slips, pressures=(5.0, 6.0, 4.0, 4.0)),
                                                  torch.full((1, 4), MID))[0, 0]  # below its partner: as MID


def test_a_constant_slip_target_never_locks_and_stops_like_the_production_abs():
    """The inner loop alone, on the true dynamics: the 0.10 target on the three 40 km/h straights (2 seeds)
    locks no wheel (the contract's definition) and stops within 5 % of ``abs`` on high and low friction; on split
    friction it stops short and turns the car (the yaw control is the policy's to learn), select-low everywhere
    keeps it straight."""
    specs = [make_episode(n, 40.0, seed=s) for n in IN_DISTRIBUTION for s in (1, 2)]
    runs = {name: run_episodes(specs, c).all_metrics() for name, c in
            (("mid", PolicyController(FixedChoices((MID,) * 4))),
             ("low", PolicyController(FixedChoices((SELECT_LOW,) * 4))), ("abs", make_controller("abs")))}
    dist = {k: [np.mean([m.distance_m for m in ms[i:i + 2]]) for i in (0, 2, 4)] for k, ms in runs.items()}
    assert not any(m.lockup for m in runs["mid"] + runs["low"])
    assert dist["mid"][0] <= 1.05 * dist["abs"][0] and dist["mid"][1] <= 1.05 * dist["abs"][1]
    assert dist["mid"][2] < dist["abs"][2] and max(m.deviation_deg for m in runs["mid"][4:]) > 10.0
    assert max(m.deviation_deg for m in runs["low"][4:]) < 1.5


def _turning(yaw_rate, pressures, steer=0.0, h=20, v=30.0):
    """An h-step window (the policy's 20 by default) at ``v`` (km/h) in which the car turns at ``yaw_rate`` (rad/s,
    + = left) with
    the steering wheel at ``steer`` (rad), the driver braking all along (past the initial build-up), every wheel at
    slip 0.02 (below every target: each would build)."""
    w = _window([(0.02,) * 4], pressures=pressures, h=h, v=v)
    w[..., OBS_CHANNELS.index("yaw_rate")] = yaw_rate
    w[..., OBS_CHANNELS.index("steer")] = steer
    w[..., OBS_CHANNELS.index("f_brake")] = 300.0
    return w


def test_the_yaw_guard_stops_the_side_the_car_turns_towards_from_building_above_its_partner():
    ch = torch.full((1, 4), MID)
    pressures = (5.0, 4.9, 3.0, 3.0 + 2 * SELECT_LOW_MARGIN_MPA)  # fl just above fr, rr far above rl
    straight = valve_codes("slip_yaw", _turning(0.0, pressures), ch, *CAR)[0]
    assert (straight == Valve.INCREASE).all()  # no turning: the slip loop's own codes
    left = valve_codes("slip_yaw", _turning(2 * YAW_RATE_TOL, pressures), ch, *CAR)[0]
    # turning left: fl (above fr) may not build; rl, 1 MPa below rr, still may; the right wheels build on
    assert left[0] == Valve.HOLD and left[2] == Valve.INCREASE and left[1] == Valve.INCREASE == left[3]
    right = valve_codes("slip_yaw", _turning(-2 * YAW_RATE_TOL, pressures), ch, *CAR)[0]
    # turning right: rr more than the margin above rl releases; fr, within YAW_HOLD_MPA below fl, holds
    assert right[3] == Valve.DECREASE and right[1] == Valve.HOLD
    assert right[0] == Valve.INCREASE == right[2]
    far_below = valve_codes("slip_yaw", _turning(2 * YAW_RATE_TOL, (3.0, 5.0, 3.0, 3.0)), ch, *CAR)[0]
    assert far_below[0] == Valve.INCREASE  # more than YAW_HOLD_MPA below fr: it may still build
    # the unguarded kind does not change, nor the guarded one within both tolerances
    assert (valve_codes("slip", _turning(2 * YAW_RATE_TOL, pressures), ch, *CAR)[0] == Valve.INCREASE).all()
    slow = 0.8 * YAW_WINDOW_TOL / (20 * DT_CONTROL)  # turning this slowly, the window's heading change stays inside
    assert (valve_codes("slip_yaw", _turning(slow, pressures), ch, *CAR)[0] == Valve.INCREASE).all()
    # below the rate tolerance, but held for the whole 0.4 s window: the heading change trips the guard
    drift = 1.5 * YAW_WINDOW_TOL / (20 * DT_CONTROL)
    assert drift < YAW_RATE_TOL and valve_codes("slip_yaw", _turning(drift, pressures), ch, *CAR)[0, 0] == Valve.HOLD


def test_the_yaw_guard_firms_up_with_the_speed():
    """The yaw a pressure difference makes grows with the speed: at 30 km/h a guarded wheel 0.1 MPa above its
    partner holds, halfway between 40 and 80 km/h still holds (its thresholds moved down by half the margin), and
    at 100 km/h it releases; the side the car does not turn towards is not affected at any speed."""
    ch = torch.full((1, 4), MID)
    pressures = (5.1, 5.0, 3.0, 3.0)
    codes = {v: valve_codes("slip_yaw", _turning(2 * YAW_RATE_TOL, pressures, v=v), ch, *CAR)[0]
             for v in (30.0, 60.0, 100.0)}
    assert codes[30.0][0] == Valve.HOLD == codes[60.0][0] and codes[100.0][0] == Valve.DECREASE
    assert all(c[1] == Valve.INCREASE for c in codes.values())
    # a guarded wheel further below its partner holds at 100 km/h where it still builds at 30 km/h
    below = (4.5, 5.0, 3.0, 3.0)
    assert valve_codes("slip_yaw", _turning(2 * YAW_RATE_TOL, below), ch, *CAR)[0, 0] == Valve.INCREASE
    assert valve_codes("slip_yaw", _turning(2 * YAW_RATE_TOL, below, v=100.0), ch, *CAR)[0, 0] == Valve.HOLD


def test_the_yaw_guard_firms_up_with_the_heading_error_on_the_side_that_turned_the_car():
    """At 30 km/h a guarded front wheel 0.2 MPa above its partner holds (inside the band); once the car has turned
    by the upper heading threshold since onset towards that side it releases, halfway there it still holds, and a
    heading error towards the other side (the car turning back) changes nothing."""
    ch = torch.full((1, 4), MID)
    pressures = (5.0, 5.2, 3.0, 3.0)  # fr above fl, the car turning right
    lo, hi = (math.radians(x) for x in HEADING_FIRM_DEG)
    w = _turning(-2 * YAW_RATE_TOL, pressures)
    fr = {psi: valve_codes("slip_yaw", w, ch, *CAR, torch.tensor([psi]))[0, 1]
          for psi in (0.0, -0.5 * (lo + hi), -hi, hi)}
    assert valve_codes("slip_yaw", w, ch, *CAR)[0, 1] == Valve.HOLD == fr[0.0] == fr[-0.5 * (lo + hi)]
    assert fr[-hi] == Valve.DECREASE and fr[hi] == Valve.HOLD
    assert valve_codes("slip_yaw", w, ch, *CAR, torch.tensor([-hi]))[0, 0] == Valve.INCREASE  # fl is not guarded


def test_the_heading_error_keeps_an_asymmetric_choice_straight_on_low_friction():
    """On the true dynamics, 70 km/h on wet basalt (the evaluation's 5 noise seeds): the left wheels at target 0.14
    and the right at 0.06 leave a front pressure difference inside the guard's band that turns the car by 3.5 deg
    when the guard sees only its 0.4 s window; with the heading error since onset it stays within the 1.5 deg gate
    (bench/RESULTS.md)."""
    specs = [make_episode("low_adhesion_straight", 70.0, seed=21 * 1000 + r) for r in range(5)]
    firm = PolicyController(FixedChoices((3, 1, 3, 1), "slip_yaw"))
    window_only = PolicyController(FixedChoices((3, 1, 3, 1), "slip_yaw"))
    window_only.policy.takes_heading = False  # the controller passes no heading error: the guard of before
    dev = {k: max(m.deviation_deg for m in run_episodes(specs, c).all_metrics())
           for k, c in (("firm", firm), ("window", window_only))}
    assert dev["firm"] < 1.5 < 2.5 < dev["window"]


def test_one_slip_target_with_the_yaw_guard_stops_straight_from_100_kmh():
    """On the true dynamics, the paper's 100 km/h high-friction stop (the evaluation's 5 noise seeds): the 0.10
    target on every wheel stays within the 1.5 deg gate and within 5 % of ``abs``; before the guard firmed up with
    the speed one run drifted by 2.2 deg (bench/RESULTS.md)."""
    specs = [make_episode("high_adhesion_straight", 100.0, seed=21 * 1000 + r) for r in range(5)]
    guarded = run_episodes(specs, PolicyController(FixedChoices((MID,) * 4, "slip_yaw"))).all_metrics()
    ref = run_episodes(specs, make_controller("abs")).all_metrics()
    assert max(m.deviation_deg for m in guarded) < 1.5 and not any(m.lockup for m in guarded)
    assert np.mean([m.distance_m for m in guarded]) <= 1.05 * np.mean([m.distance_m for m in ref])


def test_the_yaw_guard_leaves_a_car_alone_that_turns_as_its_steering_asks():
    """In a left curve the car yaws at the kinematic rate of its steering (the car's steering ratio and wheelbase):
    no yaw error, no guard; the same yaw rate with the wheel straight is a turn the driver did not ask for."""
    ch = torch.full((1, 4), MID)
    pressures = (5.0, 4.9, 3.0, 3.0)
    steer = 0.5  # rad at the steering wheel
    v = 30.0 / 3.6
    yaw = v * math.tan(steer / CAR[0]) / CAR[1]  # the kinematic yaw rate (rad/s)
    curve = valve_codes("slip_yaw", _turning(yaw, pressures, steer=steer), ch, *CAR)[0]
    assert (curve == Valve.INCREASE).all()
    assert valve_codes("slip_yaw", _turning(yaw, pressures), ch, *CAR)[0, 0] == Valve.HOLD
    # another car (a longer steering ratio) reads the same curve as turning too much
    assert valve_codes("slip_yaw", _turning(yaw, pressures, steer=steer), ch, 25.0, CAR[1])[0, 0] == Valve.HOLD


def test_with_the_yaw_guard_one_slip_target_brakes_split_friction_straight_and_as_short_as_abs():
    """On the true dynamics: the 0.10 target on every wheel turns the car by > 10 deg on split friction without the
    guard (test above); with it, the same choice stays within the 1.5 deg gate, locks nothing, and stops within
    5 % of ``abs`` on all three straights (2 seeds each)."""
    specs = [make_episode(n, 40.0, seed=s) for n in IN_DISTRIBUTION for s in (1, 2)]
    runs = {name: run_episodes(specs, c).all_metrics() for name, c in
            (("guarded", PolicyController(FixedChoices((MID,) * 4, "slip_yaw"))), ("abs", make_controller("abs")))}
    dist = {k: [np.mean([m.distance_m for m in ms[i:i + 2]]) for i in (0, 2, 4)] for k, ms in runs.items()}
    assert not any(m.lockup for m in runs["guarded"])
    assert max(m.deviation_deg for m in runs["guarded"]) < 1.5
    assert all(d <= 1.05 * a for d, a in zip(dist["guarded"], dist["abs"], strict=True))


def test_the_heading_error_is_the_same_sum_in_training_on_the_car_and_in_the_check():
    """``reward.Heading`` (training), ``act.HeadingIntegrator`` (the controller) and ``check.episode_return`` (the
    car's objective) integrate the same heading error, from the brake onset."""
    from pipeline.policy.act import HeadingIntegrator
    from pipeline.policy.check import episode_return
    from pipeline.policy.reward import Heading

    spec = make_episode("split_friction_straight", 40.0, seed=3)
    tr = run_episodes([spec], make_controller("rule"))
    obs = tr.frames[0, :tr.n_frames[0]:2].astype(np.float32)
    train, car = Heading(1, 1.0, 15.5, 2.68), HeadingIntegrator(15.5, 2.68)
    car.update(obs[:1])
    terms, psis = [], []
    for o in obs[1:]:
        terms.append(float(train.step(torch.from_numpy(o[None]))[0]))
        psis.append(float(car.update(o[None])[0]))
    assert np.allclose(-np.abs(psis), terms, atol=1e-5)
    assert abs(psis[-1]) > np.radians(10)  # rule spins the car here
    onset = int(np.argmax(obs[:, OBS_CHANNELS.index("f_brake")] > 30.0))
    stop = int(np.flatnonzero((obs[:, I_V] < 1.0) & (np.arange(len(obs)) > onset))[0])
    heading_sum = episode_return(tr, 0, 0.0) - episode_return(tr, 0, 1.0)
    assert heading_sum == pytest.approx(-sum(terms[onset:stop]), rel=1e-3)
