"""The chassis equations of the physics graph (``physics.py`` holds what they are fitted or known with): one 20 ms
control step of the wheels and the body in ``substeps`` sub-steps.

Per wheel ``i`` (speeds in m/s inside, contract units outside), with slip ``s_i = (v - w_i) / max(v, V_MIN)`` and
the normalised tyre force ``f_i = psi_i mu_i(s_i)`` (``psi_i`` the wheel's share of the car's weight):

- tyre: ``mu_i(s) = mu_side sign(s) [1 - exp(-a |s|) - b |s|]`` (Burckhardt's curve, ``|s| <= 1``), its peak
  ``mu_side`` and its shape ``a, b`` per side of the car (left, right: split friction) per *world*
  (``worlds.py``: one shape for all worlds, or one per recorded surface);
- body: ``dv/dt = -g sum_i f_i - c_0 - c_2 v^2`` (rolling resistance and drag: released brakes cannot
  decelerate the car any further);
- wheel: ``dw_i/dt = K_axle f_i - B_axle p_i + D_axle f_acc``, integrated semi-implicitly in the tyre's slip
  stiffness over ``substeps`` sub-steps of the 20 ms control step (pressure interpolated linearly), and floored
  at 0 (a brake holds a locked wheel, it cannot turn it backwards): a locked wheel slides at ``mu(1)``, below the
  peak;
- load: the front axle carries ``psi_f = psi_f0 + lambda (-a_x / g)`` (pitch under braking), split evenly by side;
  with ``pitch`` the load follows the body instead, ``a_x`` replaced by the suspension's response ``x`` to it, a
  damped second-order ``x'' = wn^2 (dv/dt - x) - 2 zeta wn x'`` carried by the roll-out (the car pitches late
  and overshoots: rear loads 20-36 % off the instantaneous formula in ABS cycles, ``bench/RESULTS.md``);
- ``ax``, the accelerometer, reads ``dv/dt`` at the end of the step plus a learned offset; with ``pitch`` also
  gravity through the pitch angle, ``kappa x`` (the body-fixed sensor tilts with the car);
- yaw: ``dr/dt = k_y (f_left - f_right) - (k_d / v) (r - k_s v steer)``: the yaw moment of the brake forces (left
  wheels braking harder turn the car left) against the tyres' yaw damping, which pulls the yaw rate to the
  steering's kinematic one and weakens with speed;
- with ``planar`` the body moves in the plane and the tyre's slip is combined (``planar.py``): the car slides and
  spins;
- with ``coupled`` the body brakes with the tyre force at the wheels' speeds after the sub-step (the tyre evaluated
  again there; the wheels' implicit step uses its linearisation); without it, with the force before it, which at 4 ms
  sub-steps is ``1 + dt`` times the tyre's stiffness the force that turns a free wheel (``bench/graph_rung.py``: 3 %
  long on dry asphalt with every parameter true).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from pipeline.contract import DT_CONTROL, KMH_PER_MS, OBS_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS, G
from pipeline.dynamics import planar
from pipeline.dynamics.worlds import gain

if TYPE_CHECKING:
    from pipeline.dynamics.physics import BrakingPhysics

V_MIN = 1.0  #: m/s: below this the slip is taken relative to 1 m/s (the slip of a standing car is undefined)
I_V, I_AX, I_AY, I_FACC, I_FB, I_YAW, I_STEER = (OBS_CHANNELS.index(c) for c in ("v", "ax", "ay", "f_acc",
                                                                            "f_brake", "yaw_rate", "steer"))
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]
I_P = [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS]
AXLE = torch.tensor([0, 0, 1, 1])  #: fl, fr, rl, rr -> front, rear
SIDE = torch.tensor([0, 1, 0, 1])  #: fl, fr, rl, rr -> left, right
FRONT_SHARE = (0.2, 0.8)  #: bounds of the front axle's share of the weight (saved models keep them)
FRONT_SHARE_PITCH = (0.1, 0.95)  #: with ``pitch``: a C-segment car carries ~0.84 on its front axle at 1 g
CORNER0 = 0.6  #: starting value of the tyre's cornering stiffness relative to its longitudinal one (fitted)


def _tyre(ph: BrakingPhysics, world: torch.Tensor, w: torch.Tensor, along: torch.Tensor,
          sideways: torch.Tensor | None, ref: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The normalised tyre force along and across each wheel and its slip stiffness ``(B, 4)`` for wheel speeds
    ``w`` (m/s), the contact points' speeds along the wheels and (``planar``, scaled by the cornering stiffness)
    across them, and the slip's reference speed ``ref``; ``sideways`` None: the car moves straight."""
    if sideways is None:
        mu, slope = ph.tyre((along - w) / ref, world)
        return mu, mu, slope
    return planar.combined_slip(lambda m: ph.tyre(m, world), (along - w) / ref, sideways / ref)


def step(ph: BrakingPhysics, obs: torch.Tensor, nxt: torch.Tensor, world: torch.Tensor,
         truth: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``PREDICTS`` at t+1 ``(B, 7)`` (with ``planar`` ``PLANAR_PREDICTS``, ``(B, 8)``; contract units) from the
    observation at t ``obs (B, 18)``, the pressures and driver inputs already known at t+1 in ``nxt (B, 18)`` and
    the episodes' world rows ``(B, 6)``; and the car's own state at t+1 (m/s: v, the wheels; then the pitch's
    ``x, x'``, the lateral speed and acceleration where carried).
    ``truth`` gives it at t (``BrakingPhysics.initial_truth``); None: the readings at t are taken as the car's."""
    axle = AXLE.to(obs.device)
    k, bgain, d = ((start * gain(q))[axle] for start, q in ((ph.k0, ph.log_k), (ph.b0, ph.log_b),
                                                            (ph.d0, ph.log_d)))
    c0, c2 = ph.c00 * gain(ph.log_c)
    psi_f0 = torch.sigmoid(ph.psi_raw[0] + ph.psi0[0])
    transfer = ph.psi0[1] * gain(ph.psi_raw[1])
    pitched, flat = ph.pitch, ph.planar
    bounds = FRONT_SHARE_PITCH if pitched or ph.sheet else FRONT_SHARE  # a sheet's car carries 0.82 at 1 g
    if (pitched or flat) and (truth is None or truth.shape[1] != 5 + 2 * pitched + 2 * flat):
        raise ValueError(f"this model's chassis needs the carried state of {5 + 2 * pitched + 2 * flat} columns "
                         "(initial_truth)")
    if pitched:
        wn, zeta, kappa = ph.pitch_gains()
        load_ax, load_rate = truth[:, 5], truth[:, 6]
    if flat:
        px, py, (yaw_gain, ratio) = ph.wheel_x, ph.wheel_y, ph.plane
        corner, vy, ay = CORNER0 * gain(ph.log_corner), truth[:, -2], truth[:, -1]
    else:  # the yaw equation of a car that stays on its line
        k_y, k_d, k_s = ph.yaw0 * gain(ph.log_yaw)
    if truth is None:
        v, w = obs[:, I_V] / KMH_PER_MS, obs[:, I_W] / KMH_PER_MS
    else:
        v, w = truth[:, 0], truth[:, 1:5]
    v_then, w_then = v, w
    ax, r = obs[:, I_AX], obs[:, I_YAW]
    p0, p1, f_acc = obs[:, I_P], nxt[:, I_P], nxt[:, [I_FACC]]
    steer = nxt[:, I_STEER].clone()  # nxt is written further on
    left = (SIDE == 0).to(obs.device)
    dt = DT_CONTROL / ph.substeps
    dv = torch.zeros_like(v)
    for j in range(ph.substeps):
        p = p0 + (p1 - p0) * (j + 1) / ph.substeps
        front = (psi_f0 + transfer * (-(load_ax if pitched else ax) / G)).clamp(*bounds)
        psi = torch.stack([front, front, 1 - front, 1 - front], 1) / 2
        if flat:  # the lateral load transfer, then the slips in the plane (``planar.py``)
            psi = (psi + ph.roll_shift * (ay / G)[:, None]).clamp_min(0.01)
            vxw, vyw, cd, sd = planar.wheel_frame(v, vy, r, steer / ratio, px, py)
            along, sideways, ref = vxw, corner * vyw, vxw.clamp_min(V_MIN)
        else:
            along, sideways, ref = v[:, None], None, v.clamp_min(V_MIN)[:, None]
        mu, across, slope = _tyre(ph, world, w, along, sideways, ref)
        f = psi * mu
        dw = k * f - bgain * p + d * f_acc
        stiff = k * psi * slope / ref  # -d(dw/dt)/dw: the tyre pulls the wheel back to the car's speed
        w = (w + dt * dw / (1.0 + dt * stiff)).clamp_min(0.0)
        if ph.coupled:  # the body gets the tyre's force at the wheels' new speeds, as the implicit step did
            mu, across, _ = _tyre(ph, world, w, along, sideways, ref)
            f = psi * mu
        resist = torch.where(v > 0, c0 + c2 * v * v, torch.zeros_like(v))
        if flat:
            dv, ay, yaw_acc = planar.body_forces(f, psi * across, cd, sd, px, py, yaw_gain)
            dv = dv - resist
            v, vy, r = (v + dt * (dv + vy * r)).clamp_min(0.0), vy + dt * (ay - v * r), r + dt * yaw_acc
        else:
            dv = -G * f.sum(1) - resist
            damp = k_d / ref[:, 0]  # 1/s, implicit: the damping is stiff at low speed
            moment = k_y * (f[:, left].sum(1) - f[:, ~left].sum(1))
            r = (r + dt * (moment + damp * k_s * v * steer)) / (1.0 + dt * damp)
            v = (v + dt * dv).clamp_min(0.0)
        ax = dv
        if pitched:
            load_ax, load_rate = ph._suspension(load_ax, load_rate, dv, wn, zeta, dt)
    lag_v, lag_w = ph.lags()
    v_read, w_read = (1 - lag_v) * v + lag_v * v_then, (1 - lag_w) * w + lag_w * w_then
    ax_read, state = dv + ph.ax_offset, [v[:, None], w]
    if pitched:
        ax_read, state = ax_read + kappa * load_ax, [*state, load_ax[:, None], load_rate[:, None]]
    if flat:
        state += [vy[:, None], ay[:, None]]
    pred = [w_read * KMH_PER_MS, (v_read * KMH_PER_MS)[:, None], ax_read[:, None], r[:, None]]
    if flat:  # the accelerometer's lateral reading: the body's lateral acceleration (``graph.PLANAR_PREDICTS``)
        pred.append(ay[:, None])
    return torch.cat(pred, 1), torch.cat(state, 1)

