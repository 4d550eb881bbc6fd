"""What one decision of the policy means: valve codes directly (the paper), or a per-wheel slip target that a
small inner loop turns into valve codes every 20 ms cycle (the default profile).

``valve`` (paper): the policy's four choices per wheel *are* the contract's valve codes.

``slip`` (default): the four choices per wheel are ``SLIP_CHOICES``: three slip targets and "select-low"
(the wheel's pressure capped at the other wheel of its axle). The inner loop is a pure function of the h-step
window (no state of its own), so the training loop, the simulator adapter, the learned model and the deployment
exports (TorchScript, ONNX) all compute the same codes from the same window. Per wheel, with the slip
``eta = 1 - w / v`` of the newest sample and its one-step extrapolation ``ahead = eta + (eta - eta_prev)``:

- ``ahead > target + BAND_HIGH`` → decrease (2); ``ahead > target - BAND_LOW`` → hold (0); else increase (1);
- during the driver's initial build-up only — the window's oldest sample is not yet braking (pedal force below
  ``ONSET_N``: the first 0.4 s of a stop), the wheel has not been in control (no slip above ``target +
  BAND_HIGH``, no pressure decrease and no held step while braking — pressure unchanged within ``HELD_MPA`` at a
  slip above ``HELD_SLIP``, where the slip loop holds, not select-low's cap during the build-up — in the
  window), ``ahead < min(FAST_SLIP, target / 2)`` and the slip did not rise by more than ``FAST_RATE`` over the
  last step (a wheel on wet basalt locks from one more code 3), *and the same holds for its axle partner* (one
  more ~4 MPa cycle on one front wheel than on the other kicks the car round: 2–4 deg at 100 km/h) — no control
  (3), the driver's fast build-up (code 3 after a dump would re-apply the master pressure in one cycle and relock
  the wheel: measured in ``bench/RESULTS.md``);
- select-low: the wheel tracks the middle target, but holds when its pressure is above the other wheel's on the
  same axle and decreases when more than ``SELECT_LOW_MARGIN_MPA`` above it (what keeps a split-friction stop
  straight: the yaw moment comes from the front pressure difference).

``slip_yaw`` (the default profile): the same choices and inner loop, then a *yaw guard* on every wheel, whatever
its choice — the stateless counterpart of production ABS's yaw-moment build-up delay. When the car turns more than
its steering asks (the yaw-rate error, measured minus kinematic, averaged over the ``YAW_SAMPLES`` newest samples,
beyond ``YAW_RATE_TOL``; or the heading change it integrates to over the window beyond ``YAW_WINDOW_TOL``), the
wheels on the side the car turns towards (left wheels brake the car round to the left) stop building near their
axle partner: from ``YAW_HOLD_MPA`` below it, increase (and the driver's build-up, code 3) becomes hold, and more
than ``SELECT_LOW_MARGIN_MPA`` above it they decrease; further below the partner the slip loop's code stands (in
the initial build-up that can be one code-3 cycle, ~4 MPa: a known gap, ``bench/RESULTS.md``). The guard firms
up with the speed, because the yaw a given pressure difference makes grows with it: between ``YAW_FIRM_KMH`` (40
and 80 km/h) both thresholds move down by up to ``YAW_FIRM_MPA`` (from 80 km/h a guarded wheel decreases as soon as
it is above its partner, and holds from 0.8 MPa below it). It also firms up with the heading error ``psi`` the car
has built up since the brake onset (the integrated yaw-rate error, ``reward.Heading``; the one thing about the stop
a 0.4 s window cannot show), on the side the car has turned towards: between ``HEADING_FIRM_DEG`` (1.0 and 1.4 deg)
the thresholds move down by up to ``YAW_FIRM_MPA`` as well, the larger of the two shifts counting. A 0.35 MPa
difference between the front wheels, inside the guard's band, turns the car at 0.02 rad/s on wet basalt at 55 km/h
for over a second (1.51 deg); the bar allows 1.5 deg, and 1.0 deg lies beyond what any 40 km/h stop of the
policies reached. The policy still
chooses how hard each wheel brakes; the guard keeps the yaw moment that choice makes in bounds, as select-low does
for one wheel. Measured on fixed choices (``bench/slip_decisions.py``): slip target 0.10 on every wheel turns the
car by 23 deg on split friction without the guard, 0.9 deg with it, and stops in 15.5 m (``abs``: 15.2 m,
1.3 deg).

Why (``bench/RESULTS.md``, "What one decision means"): with valve codes a locked wheel needs ~4–10 consecutive
``decrease`` decisions before anything improves, which one-step SAC never learns; with slip targets every choice
brakes without locking and the choices differ in what the policy is there for (how hard to brake, how straight).
"""

from __future__ import annotations

import math

import torch

from pipeline.contract import DT_CONTROL, OBS_CHANNELS, PRESSURE_CHANNELS, Valve
from pipeline.policy.reward import ONSET_N, slip, yaw_error

KINDS = ("valve", "slip", "slip_yaw")
SLIP_TARGETS = (0.06, 0.10, 0.14)  #: slip targets of choices 1, 2, 3 (dimensionless)
SELECT_LOW = 0  #: the choice that caps the wheel's pressure at the other wheel of its axle
SELECT_LOW_TARGET = 0.10  #: slip target the select-low wheel tracks otherwise
SELECT_LOW_MARGIN_MPA = 0.5  #: pressure above the axle partner (MPa) from which select-low decreases
BAND_LOW, BAND_HIGH = 0.02, 0.05  #: hold band below / decrease threshold above the target (slip)
FAST_SLIP = 0.05  #: below this slip (and half the target) an uncontrolled wheel follows the driver (code 3)
FAST_RATE = 0.01  #: ... unless its slip rose by more than this over the last step (one code 3 adds ~4 MPa)
HELD_MPA = 0.1  #: a braking step whose pressure moved less than this (MPa; sensor noise 0.02) ...
HELD_SLIP = SLIP_TARGETS[0] - BAND_LOW  #: ... at a slip some target holds at (not select-low's cap): in control
I_FB, I_V = OBS_CHANNELS.index("f_brake"), OBS_CHANNELS.index("v")
I_P = [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS]
PARTNER = [1, 0, 3, 2]  #: the other wheel of the same axle (fl-fr, rl-rr)
TARGETS = torch.tensor((SELECT_LOW_TARGET, *SLIP_TARGETS))  #: slip target per choice
YAW_RATE_TOL = 0.008  #: yaw-rate error (rad/s) beyond which the yaw guard acts
YAW_SAMPLES = 3  #: newest samples the yaw-rate error is averaged over
YAW_WINDOW_TOL = 0.001  #: heading change over the window (rad) beyond which the yaw guard acts
YAW_HOLD_MPA = 0.3  #: a guarded wheel holds from this far below its axle partner's pressure (MPa)
YAW_FIRM_KMH = (40.0, 80.0)  #: between these speeds (km/h) the guard's thresholds move down by ...
YAW_FIRM_MPA = SELECT_LOW_MARGIN_MPA  #: ... this much (MPa): above 80 km/h a guarded wheel decreases above its partner
HEADING_FIRM_DEG = (1.0, 1.4)  #: between these heading errors since onset (deg) the guard firms up by YAW_FIRM_MPA too
LEFT = torch.tensor([True, False, True, False])  #: fl, fr, rl, rr: the wheels on the left


def check_kind(kind: str) -> str:
    """``kind`` if known, else a one-line error naming the known ones."""
    if kind not in KINDS:
        raise ValueError(f"unknown decision kind {kind!r}; known: {', '.join(KINDS)}")
    return kind


def slip_codes(window: torch.Tensor, choice: torch.Tensor) -> torch.Tensor:
    """Valve codes ``(B, 4)`` (int64) from windows ``(B, h, 18)`` (contract units) and choices ``(B, 4)`` in 0..3."""
    eta = slip(window)  # (B, h, 4)
    ahead = 2.0 * eta[:, -1] - eta[:, -2]
    p = window[..., I_P]  # (B, h, 4)
    target = TARGETS.to(window)[choice]
    braking = window[..., I_FB] >= ONSET_N  # (B, h)
    step = p[:, 1:] - p[:, :-1]  # pressure change per step (B, h - 1, 4)
    held = (step.abs() < HELD_MPA) & (braking[:, 1:] & braking[:, :-1])[..., None] & (eta[:, 1:] > HELD_SLIP)
    in_control = (eta > (target + BAND_HIGH)[:, None]).any(1) | (step < -0.05).any(1) | held.any(1)
    codes = torch.full_like(choice, int(Valve.INCREASE))
    codes = torch.where(ahead > target - BAND_LOW, torch.full_like(codes, int(Valve.HOLD)), codes)
    codes = torch.where(ahead > target + BAND_HIGH, torch.full_like(codes, int(Valve.DECREASE)), codes)
    onset = (window[:, 0, I_FB] < ONSET_N)[:, None]  # the window still shows the pedal before the stop
    rising = eta[:, -1] - eta[:, -2] > FAST_RATE  # the wheel already slows faster than the car
    fast = onset & ~in_control & ~rising & (ahead < torch.clamp(target / 2, max=FAST_SLIP))
    fast = fast & fast[:, PARTNER]  # the build-up is per axle: one extra code 3 on one wheel kicks the car round
    codes = torch.where(fast, torch.full_like(codes, int(Valve.NO_CONTROL)), codes)
    return torch.where(choice == SELECT_LOW, capped_at_partner(codes, p[:, -1], 0.0), codes)


def capped_at_partner(codes: torch.Tensor, p: torch.Tensor, hold_below_mpa: float,
                      lower_mpa: torch.Tensor | float = 0.0) -> torch.Tensor:
    """``codes (B, 4)`` for wheels that may not build above their axle partner, pressures ``p (B, 4)`` (MPa): from
    ``hold_below_mpa`` below the partner's pressure every code but decrease becomes hold, and more than
    ``SELECT_LOW_MARGIN_MPA`` above it the wheel decreases (select-low, and the yaw guard); ``lower_mpa`` (MPa,
    scalar, ``(B, 1)`` or per wheel ``(B, 4)``) moves both thresholds down."""
    excess = p - p[:, PARTNER] + lower_mpa
    hold = torch.where(codes == int(Valve.DECREASE), codes, torch.full_like(codes, int(Valve.HOLD)))
    return torch.where(excess > SELECT_LOW_MARGIN_MPA, torch.full_like(codes, int(Valve.DECREASE)),
                       torch.where(excess > -hold_below_mpa, hold, codes))


def yaw_guard(window: torch.Tensor, codes: torch.Tensor, steering_ratio: float, wheelbase_m: float,
              psi: torch.Tensor | None = None) -> torch.Tensor:
    """Valve codes ``(B, 4)`` with the yaw guard applied (module docstring) for windows ``(B, h, 18)``; its
    thresholds firm up with the speed (``YAW_FIRM_KMH``: the yaw a pressure difference makes grows with it) and,
    given the heading errors since onset ``psi (B,)`` (rad, + = turned left), on the side the car has turned
    towards with their size (``HEADING_FIRM_DEG``)."""
    b, h, c = window.shape
    err = yaw_error(window.reshape(-1, c), steering_ratio, wheelbase_m).view(b, h)  # rad/s, + = turning left
    rate, turned = err[:, -YAW_SAMPLES:].mean(1), err.sum(1) * DT_CONTROL
    to_left = (rate > YAW_RATE_TOL) | (turned > YAW_WINDOW_TOL)
    to_right = (rate < -YAW_RATE_TOL) | (turned < -YAW_WINDOW_TOL)
    left = LEFT.to(window.device)[None, :]
    guarded = (to_left[:, None] & left) | (to_right[:, None] & ~left)
    lo, hi = YAW_FIRM_KMH
    firm = (YAW_FIRM_MPA * ((window[:, -1, I_V] - lo) / (hi - lo)).clamp(0.0, 1.0))[:, None].expand(b, 4)
    if psi is not None:
        psi = psi.to(window)
        lo, hi = (math.radians(x) for x in HEADING_FIRM_DEG)
        by_heading = YAW_FIRM_MPA * ((psi.abs() - lo) / (hi - lo)).clamp(0.0, 1.0)[:, None]
        side = ((psi > 0)[:, None] & left) | ((psi < 0)[:, None] & ~left)  # the wheels that turned the car
        firm = torch.maximum(firm, torch.where(side, by_heading, torch.zeros_like(by_heading)))
    return torch.where(guarded, capped_at_partner(codes, window[:, -1, I_P], YAW_HOLD_MPA, firm), codes)


def valve_codes(kind: str, window: torch.Tensor, choice: torch.Tensor, steering_ratio: float,
                wheelbase_m: float, psi: torch.Tensor | None = None) -> torch.Tensor:
    """The valve codes ``(B, 4)`` that choices ``(B, 4)`` mean under ``kind``, for windows ``(B, h, 18)``; the yaw
    guard of ``slip_yaw`` needs the car's steering ratio and wheelbase (m) for the kinematic yaw rate, and firms
    up with the heading errors since onset ``psi (B,)`` (rad) when given (``uses_heading``)."""
    if kind == "valve":
        return choice
    codes = slip_codes(window, choice)
    return yaw_guard(window, codes, steering_ratio, wheelbase_m, psi) if kind == "slip_yaw" else codes


def uses_heading(kind: str) -> bool:
    """Whether the codes of ``kind`` depend on the heading error since onset (the yaw guard's)."""
    return check_kind(kind) == "slip_yaw"


def describe(kind: str) -> dict:
    """The decision meaning, for configs and the deployment bundle (so reimplementations can follow it)."""
    if check_kind(kind) == "valve":
        return {"kind": "valve", "choices": "valve codes 0 hold, 1 increase, 2 decrease, 3 no control"}
    out = {"kind": kind, "choices": {"0": f"select-low (else slip target {SELECT_LOW_TARGET})",
                                     **{str(i + 1): f"slip target {t}" for i, t in enumerate(SLIP_TARGETS)}},
           "band_low": BAND_LOW, "band_high": BAND_HIGH, "fast_slip": FAST_SLIP, "fast_rate": FAST_RATE,
           "held_mpa": HELD_MPA, "held_slip": HELD_SLIP,
           "select_low_margin_mpa": SELECT_LOW_MARGIN_MPA, "doc": "pipeline/policy/decisions.py"}
    if kind == "slip_yaw":
        out["yaw_guard"] = {"yaw_rate_tol_rad_s": YAW_RATE_TOL, "samples": YAW_SAMPLES,
                            "window_heading_tol_rad": YAW_WINDOW_TOL, "hold_mpa": YAW_HOLD_MPA,
                            "firm_kmh": list(YAW_FIRM_KMH), "firm_mpa": YAW_FIRM_MPA,
                            "firm_heading_deg": list(HEADING_FIRM_DEG)}
    return out
