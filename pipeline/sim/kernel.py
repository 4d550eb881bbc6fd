"""The batched physics kernel: advance every episode by n 1 kHz steps, in parallel over episodes.

State lives in plain arrays so the loop compiles with ``numba``: ``state (B, NSTATE)`` (columns below),
``p``/``omega``/``mu (B, 4)``. Each step: driver pedals → master cylinder → valve modes (the new command takes
effect after the valve delay) → wheel pressures → loads → per-wheel slip, friction, tyre forces → implicit wheel
speeds → explicit body → standstill. The true observation channels of every step go into a ring buffer that the
sensor model reads with latency. ``advance.py_func`` is the same code run by the Python interpreter.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from pipeline.contract import KMH_PER_MS, G
from pipeline.sim.driver import pedal_forces
from pipeline.sim.hydraulics import HydraulicsParams, master_pressure_target, pressure_step
from pipeline.sim.road import friction_coefficients
from pipeline.sim.tyre import tyre_forces
from pipeline.sim.vehicle import VehicleParams, resistance, suspension_step, wheel_loads, wheel_speed_step

# state columns
X, Y, PSI, VX, VY, R, PITCH, PITCH_RATE, ROLL, ROLL_RATE, AX, AY, PM, F_BRAKE, F_ACC, STOPPED = range(16)
NSTATE = 16
# per-episode constants: columns of ``episode (B, NEP)``
T_BRAKE, F_TARGET, RAMP, F_CRUISE, DELTA, STEER, CURVATURE, K_START = range(8)
NEP = 8
# packed scalar parameters: index names of ``prm``
PRM = ("mass", "wheelbase_m", "cg_height", "track", "yaw_inertia", "rolling_radius", "cornering_scale",
       "drag_area", "rolling_resistance", "front_roll_share", "pitch_gain", "roll_gain", "susp_freq_hz",
       "susp_damping", "engine_torque_per_n", "mc_gain", "mc_preload", "mc_max", "mc_tau", "k_normal",
       "k_increase", "k_decrease", "rear_factor", "p0")

V_FLOOR = 1.0  #: slip denominators never fall below this speed (m/s): the usual low-speed regularisation
V_STOP = 0.05  #: below this forward speed (m/s) with the brake applied the car is at rest


def pack(vehicle: VehicleParams, hydraulics: HydraulicsParams) -> tuple[np.ndarray, np.ndarray]:
    """Scalar parameters as one float array (order ``PRM``) and per-wheel ones ``(5, 4)``: inertia, brake
    gain, x and y position, static load."""
    src = {**vehicle.__dict__, **hydraulics.__dict__}
    prm = np.array([float(src[k]) for k in PRM])
    xw, yw = vehicle.wheel_xy
    wheel = np.stack([np.asarray(vehicle.wheel_inertia), np.asarray(vehicle.brake_gain), xw, yw,
                      vehicle.static_loads])
    return prm, wheel


@njit(cache=True)
def _episode_step(t: float, dt: float, prm: np.ndarray, wheel: np.ndarray, ep: np.ndarray, starts: np.ndarray,
                  coef: np.ndarray, st: np.ndarray, p: np.ndarray, omega: np.ndarray, mu: np.ndarray,
                  mode: np.ndarray, fz: np.ndarray) -> None:
    (mass, wheelbase, cg_h, track, iz, radius, k_y, drag, crr, roll_share, pitch_gain, roll_gain, f_susp,
     z_susp, eng, mc_gain, mc_pre, mc_max, mc_tau, k_norm, k_inc, k_dec, rear_f, p0) = (
        prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7], prm[8], prm[9], prm[10], prm[11],
        prm[12], prm[13], prm[14], prm[15], prm[16], prm[17], prm[18], prm[19], prm[20], prm[21], prm[22],
        prm[23])
    f_brake, f_acc = pedal_forces(t, ep[T_BRAKE], ep[F_TARGET], ep[RAMP], ep[F_CRUISE])
    st[F_BRAKE], st[F_ACC] = f_brake, f_acc
    st[PM] += (master_pressure_target(f_brake, mc_gain, mc_pre, mc_max) - st[PM]) * (dt / mc_tau)
    for i in range(4):
        f = 1.0 if i < 2 else rear_f
        p[i] = pressure_step(p[i], st[PM], mode[i], k_norm * f, k_inc * f, k_dec * f, p0, dt)

    wheel_loads(wheel[4], mass, cg_h, wheelbase, track, roll_share, -st[PITCH] / pitch_gain,
                st[ROLL] / roll_gain, fz)
    x, y, psi, vx, vy, r = st[X], st[Y], st[PSI], st[VX], st[VY], st[R]
    cpsi, spsi = math.cos(psi), math.sin(psi)
    cdel, sdel = math.cos(ep[DELTA]), math.sin(ep[DELTA])
    fx_sum, fy_sum, mz = 0.0, 0.0, 0.0
    for i in range(4):
        cd, sd = (cdel, sdel) if i < 2 else (1.0, 0.0)
        xw, yw = wheel[2, i], wheel[3, i]
        vxh, vyh = vx - r * yw, vy + r * xw
        vxw, vyw = vxh * cd + vyh * sd, -vxh * sd + vyh * cd
        v_den = max(abs(vxw), V_FLOOR)
        sx, tan_a = (vxw - omega[i] * radius) / v_den, vyw / v_den
        c1, c2, c3 = friction_coefficients(starts, coef, ep[CURVATURE], x + xw * cpsi - yw * spsi,
                                           y + xw * spsi + yw * cpsi)
        fx, fy, stiff = tyre_forces(c1, c2, c3, fz[i], sx, tan_a, k_y)
        mu[i] = math.hypot(fx, fy) / fz[i]
        drive = 0.5 * eng * f_acc if i < 2 else 0.0
        torque = -radius * fx - wheel[1, i] * p[i] + drive
        omega[i] = wheel_speed_step(omega[i], torque, stiff, v_den, wheel[0, i], radius, dt)
        fxb, fyb = fx * cd - fy * sd, fx * sd + fy * cd
        fx_sum += fxb
        fy_sum += fyb
        mz += xw * fyb - yw * fxb

    ax = (fx_sum - resistance(vx, drag, crr, mass)) / mass
    ay = fy_sum / mass
    st[AX], st[AY] = ax, ay
    if st[STOPPED] == 0.0:
        st[X] = x + (vx * cpsi - vy * spsi) * dt
        st[Y] = y + (vx * spsi + vy * cpsi) * dt
        st[PSI] = psi + r * dt
        st[VX] = vx + (ax + vy * r) * dt
        st[VY] = vy + (ay - vx * r) * dt
        st[R] = r + mz / iz * dt
    st[PITCH], st[PITCH_RATE] = suspension_step(st[PITCH], st[PITCH_RATE], -pitch_gain * ax, f_susp, z_susp, dt)
    st[ROLL], st[ROLL_RATE] = suspension_step(st[ROLL], st[ROLL_RATE], roll_gain * ay, f_susp, z_susp, dt)
    if st[VX] < V_STOP and f_brake > 0.0:
        st[STOPPED] = 1.0
    if st[STOPPED] != 0.0:
        st[VX], st[VY], st[R] = 0.0, 0.0, 0.0
        for i in range(4):
            omega[i] = 0.0


@njit(cache=True)
def truth_row(st: np.ndarray, p: np.ndarray, omega: np.ndarray, radius: float, steer: float,
              out: np.ndarray) -> None:
    """The 18 observation channels without sensor effects, contract units and order, into ``out``.

    Accelerations are what a body-fixed accelerometer reads (gravity projected by pitch and roll; ``az``
    gravity-compensated)."""
    out[0] = st[VX] * KMH_PER_MS
    for i in range(4):
        out[1 + i] = omega[i] * radius * KMH_PER_MS
        out[11 + i] = p[i]
    out[5] = st[AX] - G * math.sin(st[PITCH])
    out[6] = st[AY] + G * math.sin(st[ROLL])
    out[7] = G * (math.cos(st[PITCH]) * math.cos(st[ROLL]) - 1.0)
    out[8], out[9], out[10] = st[PITCH_RATE], st[ROLL_RATE], st[R]
    out[15], out[16], out[17] = st[F_BRAKE], st[F_ACC], steer


@njit(parallel=True, cache=True)
def advance(n: int, k0: int, dt: float, prm: np.ndarray, wheel: np.ndarray, episode: np.ndarray,
            starts: np.ndarray, coef: np.ndarray, state: np.ndarray, p: np.ndarray, omega: np.ndarray,
            mu: np.ndarray, u_old: np.ndarray, u_new: np.ndarray, switch_at: int, ring: np.ndarray) -> None:
    """Advance all episodes by ``n`` physics steps from step index ``k0``; valve codes switch from ``u_old`` to
    ``u_new`` at absolute step ``switch_at``. Step ``k`` writes its true channels to ``ring[k % L]``. An episode's
    own clock starts at its ``K_START`` step (episodes reset at different times share one batch)."""
    size = ring.shape[0]
    for b in prange(state.shape[0]):
        fz = np.empty(4)
        for j in range(n):
            k = k0 + j
            mode = u_old[b] if k < switch_at else u_new[b]
            _episode_step((k - episode[b, K_START]) * dt, dt, prm, wheel, episode[b], starts[b], coef[b],
                          state[b], p[b], omega[b], mu[b], mode, fz)
            truth_row(state[b], p[b], omega[b], prm[5], episode[b, STEER], ring[(k + 1) % size, b])
