"""The hydraulics of the physics graph as pure tensor equations: the master cylinder from the pedal force, and
per valve code the turbulent-orifice law ``dp/dt = k dp' / sqrt(|dp'| + p_reg)`` towards the master (no control,
code 3: both ways; increase, 1: up only), to the accumulator (decrease, 2: ``dp' = -p``) or none (hold, 0).
The fitted gains live in ``physics.BrakingPhysics``; pressures in MPa, forces in N, times in s.
"""

from __future__ import annotations

import torch

from pipeline.contract import Valve

#: starting values of the hydraulics (every one fitted): master gain (MPa/N), pedal preload (N), booster limit (MPa),
#: orifice gains (MPa/s per sqrt(MPa)) of no control, increase and decrease
HYD_INIT = {"gain": 0.03, "preload": 10.0, "p_max": 20.0, "k": (40.0, 5.0, 20.0)}
P_REG = 0.05  #: orifice regularisation (MPa): the flow law is smooth at zero pressure difference


def master(f_brake: torch.Tensor, gain: torch.Tensor, preload: torch.Tensor, p_max: torch.Tensor) -> torch.Tensor:
    """Master-cylinder pressure ``(B, 1)`` (MPa) for pedal forces ``f_brake (B,)`` (N)."""
    return torch.minimum((gain * (f_brake - preload)).clamp(min=0.0), p_max)[:, None]


def valve_step(p: torch.Tensor, pm: torch.Tensor, k: torch.Tensor, code: torch.Tensor, dt: float) -> torch.Tensor:
    """Wheel pressures ``(B, 4)`` after ``dt`` under valve codes ``code (B, 4)``, from ``p (B, 4)`` with the master
    at ``pm (B, 1)`` and orifice gains ``k (4, 3)`` per wheel (no control, increase, decrease)."""
    to_master = pm - p
    flow = to_master / torch.sqrt(to_master.abs() + P_REG)
    normal = p + dt * k[:, 0] * flow
    normal = torch.where((normal - pm) * (p - pm) < 0, pm.expand_as(p), normal)  # never past the master
    inc = torch.minimum(p + dt * k[:, 1] * flow.clamp_min(0.0), torch.maximum(p, pm))
    dec = (p - dt * k[:, 2] * p / torch.sqrt(p + P_REG)).clamp_min(0.0)
    return torch.where(code == int(Valve.NO_CONTROL), normal, torch.where(
        code == int(Valve.INCREASE), inc, torch.where(code == int(Valve.DECREASE), dec, p)))


def pressures(p: torch.Tensor, pm: torch.Tensor, k: torch.Tensor, u: torch.Tensor, substeps: int, dt: float,
              u_prev: torch.Tensor | None = None, late: torch.Tensor | None = None) -> torch.Tensor:
    """Wheel pressures ``(B, 4)`` after ``substeps`` sub-steps of ``dt`` under codes ``u (B, 4)``; with ``u_prev``
    and ``late`` (sub-steps, a scalar tensor) the previous codes act over the first ``late`` sub-steps (a share of
    a sub-step blends the two)."""
    u = u.long()
    for j in range(substeps):
        if u_prev is None or late is None:
            p = valve_step(p, pm, k, u, dt)
        else:  # the share of this sub-step still under the previous code
            share = (late - j).clamp(0.0, 1.0)
            p = share * valve_step(p, pm, k, u_prev.long(), dt) + (1.0 - share) * valve_step(p, pm, k, u, dt)
    return p.clamp_min(0.0)
