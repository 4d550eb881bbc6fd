"""The car's body in the plane, for the physics graph (``dynamics.planar``): the car slides sideways and spins, as
a braking car on split friction does when a wheel locks (``bench/graph_rung.py``: `rule` turns the car 47° there,
`random` 65°; a graph that only brakes forwards stops them 21-27 % too late with every parameter true).

Per wheel ``i`` at ``(x_i, y_i)`` from the centre of gravity (m; x forward, y left), the front wheels steered by
``delta`` (rad), the contact point moves at ``(v - r y_i, v_y + r x_i)`` in the body frame; in the wheel's frame its
longitudinal slip is ``s_x = (v_x,w - w_i) / v_x,w`` and its lateral slip ``s_y = k_c v_y,w / v_x,w`` (``k_c`` the
tyre's cornering stiffness relative to its longitudinal one). The tyre's friction ``mu(|s|)`` (Burckhardt's curve)
acts against the slip vector ``s = (s_x, s_y)`` (the friction ellipse of a combined slip). The body:
``dv/dt = a_x + v_y r``, ``dv_y/dt = a_y - v r``, ``dr/dt = (m g / I_z) sum_i (x_i F_y,i - y_i F_x,i)``, with the
tyre forces ``F`` per unit of the car's weight. Forces here are per unit weight; speeds m/s; angles rad.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from pipeline.contract import G

FRONT = torch.tensor([1.0, 1.0, 0.0, 0.0])  #: fl, fr, rl, rr: steered
SLIP_EPS = 1e-6  #: the combined slip of a free-rolling wheel going straight: ``|s|`` is never exactly 0


def geometry(x_front: float, x_rear: float, half_track: float, yaw_gain: float, steering_ratio: float,
             roll_transfer: float, roll_front: float) -> dict[str, torch.Tensor]:
    """The plane's constants from the data sheet's geometry (``datasheet.KEYS[LONGITUDINAL:]``): the wheels'
    positions ``x, y (4,)`` (m), each wheel's share of the weight gained per g of lateral acceleration
    ``roll_shift (4,)`` (left wheels lose it when the car accelerates to the left), ``yaw_gain`` and the
    ``steering_ratio``."""
    t = lambda *v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    return {"wheel_x": t(x_front, x_front, x_rear, x_rear), "wheel_y": t(half_track, -half_track, half_track,
                                                                          -half_track),
            "roll_shift": t(-roll_front, roll_front, roll_front - 1, 1 - roll_front) * roll_transfer,
            "plane": t(yaw_gain, steering_ratio)}


def wheel_frame(v: torch.Tensor, vy: torch.Tensor, r: torch.Tensor, delta: torch.Tensor, x: torch.Tensor,
                y: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The contact points' speeds along and across each wheel ``(B, 4)`` (m/s) from the body's ``v, vy, r (B,)``
    and the front wheels' steering ``delta (B,)``; and the wheels' ``cos, sin`` of their steering ``(B, 4)``."""
    front = FRONT.to(v.device)
    cd = 1.0 + front * (torch.cos(delta)[:, None] - 1.0)
    sd = front * torch.sin(delta)[:, None]
    vxh, vyh = v[:, None] - r[:, None] * y, vy[:, None] + r[:, None] * x
    return vxh * cd + vyh * sd, -vxh * sd + vyh * cd, cd, sd


def combined_slip(mu: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]], sx: torch.Tensor,
                  sy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The normalised tyre force along the wheel (braking positive) and across it (along the lateral slip), and its
    stiffness ``d(along)/d(s_x)`` (>= 0: the wheel's implicit step uses it), from the slips ``(B, 4)`` and the
    curve ``mu(|s|) -> (mu, dmu/ds >= 0)``."""
    sig = torch.sqrt(sx * sx + sy * sy + SLIP_EPS * SLIP_EPS)  # smooth at 0: sqrt's gradient there is infinite
    m, dm = mu(sig)
    ux, uy = sx / sig, sy / sig
    return m * ux, m * uy, dm * ux * ux + m / sig * uy * uy


def body_forces(along: torch.Tensor, across: torch.Tensor, cd: torch.Tensor, sd: torch.Tensor, x: torch.Tensor,
                y: torch.Tensor, yaw_gain: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The body's accelerations from the tyres (m/s²; ``a_x``, ``a_y``) and its yaw acceleration (rad/s²) from the
    per-wheel forces per unit weight ``(B, 4)`` (``along``: braking positive, ``across``: along the lateral slip,
    both opposing it on the car), ``yaw_gain = m g / I_z`` (1/m s²)."""
    fx, fy = -along * cd + across * sd, -along * sd - across * cd  # on the car, body frame
    return G * fx.sum(1), G * fy.sum(1), yaw_gain * (x * fy - y * fx).sum(1)
