"""A production-style ABS baseline: the Bosch control cycle (Bosch Automotive Handbook, "Antilock braking
system", control cycle on high and low friction), sampled at the policy's 50 Hz on the same valve codes.

Per controlled channel a state machine on wheel peripheral acceleration ``a`` (m/s², from consecutive wheel
speeds, relative to the car's measured acceleration) and slip against the reference speed:

1. ``INACTIVE`` (code 3): pressure follows the driver. ``a < -a_dec`` or slip > ``slip_min`` → ``HOLD_DEC``;
   slip > ``slip_on`` → ``DUMP``.
2. ``HOLD_DEC`` (0): hold; slip > ``slip_on`` → ``DUMP``; ``a > +a_inc`` → ``HOLD_ACC``; neither deceleration
   nor slip any more (the wheel only lagged a fast pressure rise) → ``STEP``.
3. ``DUMP`` (2): decrease for at most ``dump_max`` samples while the wheel decelerates or slips, → ``HOLD_ACC``.
4. ``HOLD_ACC`` (0): hold while the wheel spins up; ``a > +a_big`` → ``BUILD``; ``a < +a_inc`` → ``STEP``.
5. ``BUILD`` (1): increase while ``a > +a_big`` (the wheel has more grip than used), then ``HOLD_ACC``.
6. ``STEP`` (1/0/0...): step-wise build, one increase every ``step_period`` samples, until ``a < -a_dec`` with
   slip above ``slip_min`` (or slip above ``slip_on``) → ``DUMP``; no initial hold in later cycles. Below
   ``memory_fraction`` of the pressure at which the wheel last became unstable it builds on every sample
   (the pressure memory of production ABS).

A slip above ``slip_max`` dumps from any phase. Front wheels are controlled individually, the rear axle
select-low (the rear wheel nearer to locking drives one state machine for both). On split friction a yaw-moment
build-up delay caps the high-friction front wheel at the low wheel's pressure plus a margin that grows while the
car stays straight and shrinks when the measured yaw rate departs from the steering's (the yaw-rate sensor of
an ESC-equipped car): our driver holds the wheel still and never counter-steers, so this is what keeps the car
straight. Electronic brake-force distribution (EBD) holds the rear pressure while the rear wheels slip more than
the fronts before ABS control starts. Below ``v_off_kmh`` the ABS switches off.

The reference speed is the car's measured ground speed ``v``, corrected per wheel by the yaw rate for its
lateral position (curve compensation). Production ABS estimates it from the wheel speeds; giving it the
measured channel makes this baseline an upper bound on a real one. Thresholds: :class:`AbsParams`, tuned on
this simulator (see ``bench/RESULTS.md`` for what it achieves).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.contract import (
    DT_CONTROL,
    KMH_PER_MS,
    OBS_CHANNELS,
    PRESSURE_CHANNELS,
    Valve,
    expected_yaw_rate,
)
from pipeline.sim.controllers.base import I_V, I_W, Controller
from pipeline.sim.vehicle import VehicleParams

I_P = [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS]
I_AX = OBS_CHANNELS.index("ax")
I_YAW = OBS_CHANNELS.index("yaw_rate")
I_STEER = OBS_CHANNELS.index("steer")
STEERING_RATIO, WHEELBASE_M = VehicleParams.steering_ratio, VehicleParams.wheelbase_m
WHEEL_Y = VehicleParams().wheel_xy[1]
INACTIVE, HOLD_DEC, DUMP, HOLD_ACC, BUILD, STEP = range(6)
PHASE_CODE = np.array([Valve.NO_CONTROL, Valve.HOLD, Valve.DECREASE, Valve.HOLD, Valve.INCREASE, Valve.HOLD])


@dataclass(frozen=True)
class AbsParams:
    """Thresholds of the control cycle (accelerations in m/s² at the tyre circumference)."""

    a_dec: float = 15.0  #: -a: wheel deceleration threshold, relative to the car's (measured ax)
    a_inc: float = 6.0  #: +a: wheel acceleration threshold
    a_big: float = 20.0  #: +A: large re-acceleration: the wheel can take more pressure
    slip_on: float = 0.15  #: slip threshold (lambda_1) that starts a pressure decrease
    slip_min: float = 0.05  #: below this slip a deceleration alone does not dump (a pressure step's transient)
    slip_max: float = 0.35  #: slip that always dumps
    dump_max: int = 1  #: longest pressure decrease (samples) before a hold, unless slip exceeds slip_max
    step_period: int = 3  #: step build: one increase every this many samples (20 ms each)
    memory_fraction: float = 0.8  #: re-build without pauses up to this share of the last lock pressure
    v_off_kmh: float = 4.0  #: control off below this speed
    ebd_slip: float = 0.02  #: EBD: rear slip above the fronts' that holds rear pressure
    ebd_slip_max: float = 0.04  #: EBD: rear slip that holds rear pressure whatever the fronts do
    gma_confirm: int = 1  #: samples one front wheel must be in control alone before split friction is assumed
    gma_margin: float = 0.5  #: yaw-moment build-up delay: initial pressure margin (MPa)
    gma_rate: float = 1.5  #: growth of the margin while the car stays straight (MPa/s)
    gma_yaw_tol: float = 0.015  #: yaw-rate error (rad/s) above which the margin shrinks at 3x the rate


class AbsController(Controller):
    """Bosch-style ABS on measured wheel speeds, vehicle speed and wheel pressures."""

    name = "abs"

    def __init__(self, params: AbsParams | None = None) -> None:
        self.prm = params or AbsParams()

    def reset(self, seeds: np.ndarray) -> None:
        super().reset(seeds)
        b = len(self.seeds)
        self.phase = np.full((b, 3), INACTIVE)  # channels: fl, fr, rear axle
        self.w_prev: np.ndarray | None = None
        self.step_count = np.zeros((b, 3), dtype=np.int64)
        self.p_mem = np.zeros((b, 3))
        self.one_side = np.zeros(b, dtype=np.int64)  # samples with exactly one front wheel in control
        self.low_side = np.full(b, -1)  # front wheel (0 fl, 1 fr) on the low-friction side, -1 = not split
        self.margin = np.zeros(b)  # yaw-moment build-up delay: allowed front pressure difference (MPa)

    def _advance(self, ph: np.ndarray, a: np.ndarray, slip: np.ndarray, cnt: np.ndarray) -> np.ndarray:
        """One transition of every channel's state machine (pure on arrays of shape ``(B, 3)``)."""
        q = self.prm
        dec, acc, big = a < -q.a_dec, a > q.a_inc, a > q.a_big
        high_slip = slip > q.slip_on
        new = ph.copy()
        new[(ph == INACTIVE) & (dec | (slip > q.slip_min))] = HOLD_DEC
        new[(ph == INACTIVE) & high_slip] = DUMP  # already past the threshold at the first look
        new[(ph == HOLD_DEC) & high_slip] = DUMP
        new[(ph == HOLD_DEC) & acc] = HOLD_ACC
        new[(ph == HOLD_DEC) & ~dec & ~acc & ~high_slip] = STEP  # false alarm (fast build): resume building
        new[(ph == DUMP) & ((~dec & ~high_slip) | (cnt + 1 >= q.dump_max))] = HOLD_ACC
        new[(ph == HOLD_ACC) & big] = BUILD
        new[(ph == HOLD_ACC) & ~acc & ~big] = STEP
        new[(ph == BUILD) & ~big] = HOLD_ACC
        new[(ph == STEP) & ((dec & (slip > q.slip_min)) | high_slip)] = DUMP
        new[(ph != INACTIVE) & (ph != DUMP) & (slip > q.slip_max)] = DUMP
        new[(ph == DUMP) & (slip > q.slip_max)] = DUMP
        return new

    def act(self, obs: np.ndarray) -> np.ndarray:
        q = self.prm
        v = obs[:, I_V]
        w = obs[:, I_W]
        p = obs[:, I_P]
        w_prev = w if self.w_prev is None else self.w_prev
        self.w_prev = w
        a_w = (w - w_prev) / KMH_PER_MS / DT_CONTROL - obs[:, I_AX, None]  # relative to the car
        # Per-wheel reference speed: the hub moves at v - yaw_rate * y_i (inner wheels roll slower in a curve).
        vref = np.maximum(v[:, None] - obs[:, [I_YAW]] * WHEEL_Y * KMH_PER_MS, 1e-3)
        slip_w = 1.0 - w / vref
        rear = np.where(slip_w[:, 2] >= slip_w[:, 3], 2, 3)  # select-low: the rear wheel nearer to locking
        rows = np.arange(len(v))
        a = np.stack([a_w[:, 0], a_w[:, 1], a_w[rows, rear]], axis=1)
        slip = np.stack([slip_w[:, 0], slip_w[:, 1], slip_w[rows, rear]], axis=1)

        pch = np.stack([p[:, 0], p[:, 1], np.minimum(p[:, 2], p[:, 3])], axis=1)
        new = self._advance(self.phase, a, slip, self.step_count)
        new[v < q.v_off_kmh] = INACTIVE
        self.p_mem = np.where((new == DUMP) & (self.phase != DUMP), pch, self.p_mem)  # pressure at instability
        self.step_count = np.where(new == self.phase, self.step_count + 1, 0)  # samples since entering the phase
        self.phase = new
        codes = PHASE_CODE[self.phase].astype(np.int64)
        stepping = self.phase == STEP
        fast = pch < q.memory_fraction * self.p_mem  # quick re-build to just below the remembered pressure
        codes[stepping & (fast | (self.step_count % q.step_period == 0))] = Valve.INCREASE

        # Electronic brake-force distribution: before the rear axle is in ABS control, hold its pressure once
        # the rear wheels slip more than the fronts or than ebd_slip_max (keeps the rear from locking first).
        ebd = (self.phase[:, 2] == INACTIVE) & ((slip[:, 2] > slip[:, :2].mean(axis=1) + q.ebd_slip)
                                                | (slip[:, 2] > q.ebd_slip_max))
        codes[ebd, 2] = Valve.HOLD
        u = np.stack([codes[:, 0], codes[:, 1], codes[:, 2], codes[:, 2]], axis=1)
        yaw_err = obs[:, I_YAW] - expected_yaw_rate(v, obs[:, I_STEER], STEERING_RATIO, WHEELBASE_M)
        return self._yaw_moment_delay(u, p, yaw_err)

    def _yaw_moment_delay(self, u: np.ndarray, p: np.ndarray, yaw_err: np.ndarray) -> np.ndarray:
        """Cap the high-friction front wheel at the low wheel's pressure plus the margin (split friction).

        The low side is the front wheel that has been in control alone for ``gma_confirm`` samples; then the
        other front wheel may hold at most ``p_low + margin`` and dumps when it is more than 1 MPa above.
        """
        q = self.prm
        active = self.phase[:, :2] != INACTIVE
        self.one_side = np.where(active[:, 0] ^ active[:, 1], self.one_side + 1, 0)
        first = (self.low_side < 0) & (self.one_side >= q.gma_confirm)
        self.low_side = np.where(first, np.where(active[:, 0], 0, 1), self.low_side)
        self.margin = np.where(first, q.gma_margin, self.margin)
        rows = np.flatnonzero(self.low_side >= 0)
        lo = self.low_side[rows]
        hi = 1 - lo
        excess = p[rows, hi] - p[rows, lo] - self.margin[rows]
        code = u[rows, hi]
        code = np.where((excess > 0) & ((code == Valve.INCREASE) | (code == Valve.NO_CONTROL)), Valve.HOLD, code)
        u[rows, hi] = np.where(excess > 1.0, Valve.DECREASE, code)
        rate = np.where(np.abs(yaw_err) < q.gma_yaw_tol, q.gma_rate, -3.0 * q.gma_rate)
        self.margin = np.clip(self.margin + rate * DT_CONTROL, 0.0, 20.0)
        return u
