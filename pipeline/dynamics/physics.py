"""Physics where physics is known: the wheel and speed modules of the causal graph as a braking car's equations,
with what the data must tell learned — the tyre's force–slip curve and friction level, the brake and tyre gains,
the load transfer, the resistance (issue "A learned model that is right in closed loop from the brake onset").

The chassis equations (wheels, body, loads, accelerometer, yaw) are ``chassis.py``; the hydraulics'
``hydraulics.py``. Here: what they are fitted with, or known from the car's data sheet (``datasheet.py``):

- hydraulics (the pressure node): ``hydraulics.py``, rates per axle; with ``valve_delay`` a code acts a fitted
  share (up to one step) of its step late, the previous code holding for that share (the valve's switching, the
  bus and the resampling put a code's effect 5-25 ms after its sample).

With ``sensor_lag`` the sensors read late, as a car's do (its ground-speed estimate and wheel-speed sensors are
filtered and sampled before the bus): the equations carry the car's own speeds as a state of the roll-out
(``truth``, from ``initial_truth`` at the window's end), and the channels read ``(1 - l) x(t+1) + l x(t)``, a
fitted lag ``l`` of up to one 20 ms step for the ground speed and one for the wheels. The slip the tyre sees is
then the car's, not the readings' (under 10 m/s² a 10 ms difference in lag biases the read slip by 0.006 at
40 km/h and 0.05 at 5 km/h; ``bench/RESULTS.md``, "What the tyre fit gets wrong").

A *world* is the friction seen in one recorded run (``worlds.py``), fitted with everything else by the model's
roll-out likelihood. A model episode draws one recorded world and keeps it to its end, so from the brake onset
the model is one of the surfaces the car has shown, not a blend of them; the policy does not see it.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from pipeline.contract import (
    DT_CONTROL,
    KMH_PER_MS,
    PRESSURE_CHANNELS,
)
from pipeline.dynamics import chassis, hydraulics
from pipeline.dynamics.chassis import AXLE, CORNER0, I_AX, I_AY, I_FB, I_P, I_V, I_W, I_YAW, SIDE
from pipeline.dynamics.datasheet import KEYS, LONGITUDINAL
from pipeline.dynamics.graph import PHYSICS_PREDICTS as PREDICTS
from pipeline.dynamics.graph import PLANAR_PREDICTS
from pipeline.dynamics.hydraulics import HYD_INIT
from pipeline.dynamics.planar import geometry as plane_geometry
from pipeline.dynamics.worlds import LOG_RANGE, WorldTable
from pipeline.dynamics.worlds import gain as _gain

EQUATIONS = ("hydraulics", "chassis")  #: the graph nodes these equations can compute (``graph.Node.physics``)
#: starting values of the car's gains (generic C-segment car; every one is fitted): tyre-to-wheel gain r^2 m g / J
#: (m/s² per unit of normalised force), brake gain r k / J (m/s² per MPa), drive gain (m/s² per N of pedal force)
INIT = {"k": (1000.0, 1000.0), "b": (50.0, 50.0), "d": (1.0, 0.1), "psi_f0": 0.55, "transfer": 0.1, "c0": 0.1,
        "c2": 4e-4, "yaw": (2.0, 20.0, 1 / (15.5 * 2.68))}  # yaw: k_y (rad/s² per g), k_d (m/s²), k_s (1/m)
PSI_LOGIT0 = math.log(INIT["psi_f0"] / (1.0 - INIT["psi_f0"]))  #: the front share's starting logit
#: starting values of the body's pitch (fitted): natural frequency (Hz), damping ratio, accelerometer gravity gain
PITCH_INIT = (1.5, 0.5, 0.04)
STEP_MS = 1000.0 * DT_CONTROL
#: ``dynamics.timing``: how late the ground speed and the wheel speeds are read, and how late a valve code acts,
#: after the pressure readings (ms; the sensors' latencies and the CAN frames' ages): the fit's starting point
TIMING_KEYS = ("ground_speed_ms", "wheels_ms", "valve_ms")
LAG_CHANNELS = [0, 1, 1, 1, 1]  #: the truth state's columns (v, w_fl..w_rr) -> their lag (ground speed, wheels)
__all__ = ["CORNER0", "LOG_RANGE", "BrakingPhysics"]


class BrakingPhysics(WorldTable):
    """The physics node: ``worlds`` fitted worlds (one per training episode; ``mode``, ``surfaces`` and ``spread``
    as in ``worlds.py``), ``substeps`` per control step; ``known``: the car's data-sheet gains (``datasheet.py``),
    which are then not fitted; ``coupled``: the body brakes with the tyre force at the wheels' new speeds;
    ``materials``: the road materials of the surfaces (``worlds.py``); ``timing``: where the fitted sensor lags
    and valve delay start (``TIMING_KEYS``, ms after the pressure readings)."""

    def __init__(self, worlds: int, substeps: int = 5, sensor_lag: bool = False, mode: str = "run",
                 surfaces: tuple[str, ...] = (), spread: float = 0.1, pitch: bool = False,
                 valve_delay: bool = False, known: tuple[float, ...] = (), coupled: bool = False,
                 planar: bool = False, materials: tuple[tuple[str, str, str], ...] = (),
                 timing: tuple[float, ...] = ()) -> None:
        super().__init__(worlds, mode, surfaces, spread, materials)
        self.substeps, self.coupled, self.planar, self.sheet = substeps, coupled, planar, bool(known)
        if planar and len(known) < len(KEYS):
            raise ValueError("a car in the plane (dynamics.planar) needs its data sheet (dynamics.car)")
        if planar:  # the tyre's cornering stiffness relative to its longitudinal one: log multiple of CORNER0
            self.log_corner = nn.Parameter(torch.zeros(()))
            for name, value in plane_geometry(*known[LONGITUDINAL:]).items():
                self.register_buffer(name, value, persistent=False)
        self.sensor_lag, self.pitch, self.valve_delay = sensor_lag, pitch, valve_delay
        if pitch:  # log multiples of PITCH_INIT
            self.log_pitch = nn.Parameter(torch.zeros(3))
            self.register_buffer("pitch0", torch.tensor(PITCH_INIT), persistent=False)
        # where the fitted timing starts (``timing``: ground speed, wheels, valve in ms; (): half a step each)
        start = [math.log(t / (STEP_MS - t)) for t in timing] if timing else [0.0, 0.0, 0.0]
        if valve_delay:  # the logit of the delay's share of a step
            self.delay_raw = nn.Parameter(torch.tensor(start[2]))
        if sensor_lag:  # ground speed, wheel speeds: the logit of the lag's share of a step
            self.lag_raw = nn.Parameter(torch.tensor(start[:2]))
        # every gain is positive: value = start * exp(parameter), the parameter starts at 0
        self.log_k, self.log_b, self.log_d = (nn.Parameter(torch.zeros(2)) for _ in range(3))
        self.log_c = nn.Parameter(torch.zeros(2))
        self.psi_raw = nn.Parameter(torch.zeros(2))  # front static share, load transfer (logit / log)
        self.log_yaw = nn.Parameter(torch.zeros(3))  # yaw moment gain, yaw damping, steering gain
        self.ax_offset = nn.Parameter(torch.zeros(()))
        # of the normalised one-step deltas of the chassis' outputs (``graph.PLANAR_PREDICTS`` in the plane)
        self.log_std = nn.Parameter(torch.full((len(PLANAR_PREDICTS if planar else PREDICTS),), -1.0))
        self.log_mc = nn.Parameter(torch.zeros(3))  # master gain, preload, limit
        self.log_orifice = nn.Parameter(torch.zeros(2, 3))  # per axle: no control, increase, decrease
        self.p_log_std = nn.Parameter(torch.full((len(PRESSURE_CHANNELS),), -1.0))
        self.register_buffer("mc0", torch.tensor((HYD_INIT["gain"], HYD_INIT["preload"], HYD_INIT["p_max"])),
                             persistent=False)
        self.register_buffer("orifice0", torch.tensor(HYD_INIT["k"]), persistent=False)
        self.register_buffer("k0", torch.tensor(INIT["k"]), persistent=False)
        self.register_buffer("b0", torch.tensor(INIT["b"]), persistent=False)
        self.register_buffer("d0", torch.tensor(INIT["d"]), persistent=False)
        self.register_buffer("c00", torch.tensor((INIT["c0"], INIT["c2"])), persistent=False)
        self.register_buffer("yaw0", torch.tensor(INIT["yaw"]), persistent=False)
        self.register_buffer("psi0", torch.tensor((PSI_LOGIT0, INIT["transfer"])), persistent=False)
        if known:  # the car's data sheet (``datasheet.py``): these gains are known, not fitted
            kf, kr, bf, br, share, transfer, c0, c2 = known[:LONGITUDINAL]
            for buf, val in ((self.k0, (kf, kr)), (self.b0, (bf, br)), (self.c00, (c0, c2)),
                             (self.psi0, (math.log(share / (1.0 - share)), transfer))):
                buf.copy_(torch.tensor(val))
            for q in (self.log_k, self.log_b, self.log_c, self.psi_raw):
                q.requires_grad_(False)

    # --- the sensors ---------------------------------------------------------------------------------------
    def lags(self) -> torch.Tensor:
        """The fitted lag of the ground speed and of the wheel speeds ``(2,)``, in 20 ms steps (0: none)."""
        return torch.sigmoid(self.lag_raw) if self.sensor_lag else self.log_c.new_zeros(2)

    def initial_truth(self, window: torch.Tensor, lateral: torch.Tensor | None = None) -> torch.Tensor:
        """The car's own state ``(B, 5 + 2 pitch + 2 planar)`` at the end of a window ``(B, h, 18)`` of readings
        (contract units) that lag by ``lags``: its speeds (v, w_fl..w_rr; m/s), the last reading moved on by its lag
        times the last change; with ``pitch`` then the suspension's state ``(x, x')`` (m/s², m/s³): its response
        run over the window's accelerometer readings; with ``planar`` then the lateral speed (m/s), ``a_y - v r``
        summed over the window from ``lateral (B,)``, its value at the window's first sample (m/s; None: 0, right
        for a window that starts on the straight before the brake onset; ``data.lateral_speed``), and the lateral
        acceleration (m/s², the last reading)."""
        cols = [I_V, *I_W]
        last, prev = window[:, -1, cols], window[:, -2, cols]
        state = [(last + self.lags()[LAG_CHANNELS] * (last - prev)).clamp_min(0.0) / KMH_PER_MS]
        if self.pitch:
            wn, zeta, kappa = self.pitch_gains()
            ax = (window[:, :, I_AX] - self.ax_offset) / (1.0 + kappa)
            x, rate = ax[:, 0], torch.zeros_like(ax[:, 0])
            for t in range(1, window.shape[1]):  # with the roll-out's sub-steps: as stable as the roll-out
                for _ in range(self.substeps):
                    x, rate = self._suspension(x, rate, ax[:, t], wn, zeta, DT_CONTROL / self.substeps)
            state += [x[:, None], rate[:, None]]
        if self.planar:  # the lateral speed on from its value at the window's start (``lateral``); the last a_y
            side = window[:, :-1, I_AY] - window[:, :-1, I_V] / KMH_PER_MS * window[:, :-1, I_YAW]
            vy = DT_CONTROL * side.sum(1, keepdim=True)
            state += [vy if lateral is None else vy + lateral[:, None], window[:, -1, [I_AY]]]
        return torch.cat(state, 1)

    def pitch_gains(self) -> torch.Tensor:
        """The body's pitch ``(wn (rad/s), zeta, kappa)``: natural frequency, damping ratio, accelerometer gain."""
        wn, zeta, kappa = self.pitch0 * _gain(self.log_pitch)
        return torch.stack([2 * math.pi * wn, zeta, kappa])

    @staticmethod
    def _suspension(x: torch.Tensor, rate: torch.Tensor, target: torch.Tensor, wn: torch.Tensor, zeta: torch.Tensor,
                    dt: float) -> tuple[torch.Tensor, torch.Tensor]:
        """One semi-implicit Euler step of ``x'' = wn^2 (target - x) - 2 zeta wn x'``."""
        rate = rate + dt * (wn * wn * (target - x) - 2.0 * zeta * wn * rate)
        return x + dt * rate, rate

    # --- the equations ------------------------------------------------------------------------------------
    def tyre(self, s: torch.Tensor, world: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``mu(s)`` and ``dmu/ds`` (>= 0 part) per wheel for slips ``s (B, 4)`` and world rows ``(B, 6)``
        (``worlds.py``: level, then shape ``a``, ``b``, per side)."""
        side = SIDE.to(s.device)
        mu_side, a, b = world[:, side], world[:, 2 + side], world[:, 4 + side]
        m = s.abs().clamp(max=1.0)
        e = torch.exp(-a * m)
        mu = mu_side * torch.sign(s) * (1.0 - e - b * m)
        return mu, mu_side * (a * e - b).clamp_min(0.0)

    def forward(self, obs: torch.Tensor, nxt: torch.Tensor, world: torch.Tensor, truth: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """One control step of the chassis (``chassis.step``)."""
        return chassis.step(self, obs, nxt, world, truth)

    def equation(self, name: str, obs: torch.Tensor, nxt: torch.Tensor, u: torch.Tensor, world: torch.Tensor | None,
                 truth: torch.Tensor | None = None, u_prev: torch.Tensor | None = None
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """The prediction at t+1 (contract units) of the graph node computed by equations ``name`` (one of
        ``EQUATIONS``), the log-std of its normalised one-step deltas, and the car's own state at t+1 (the
        chassis; None for the hydraulics). ``u_prev``: the previous step's codes (``valve_delay``)."""
        if name == "hydraulics":
            return self.pressures(obs, nxt, u, u_prev), self.p_log_std, None
        if name == "chassis":
            if world is None:
                raise ValueError("the chassis equations need each episode's world")
            pred, truth_next = self(obs, nxt, world, truth)
            return pred, self.log_std, truth_next
        raise ValueError(f"unknown physics equations {name!r}; known: {', '.join(EQUATIONS)}")

    def delay(self) -> torch.Tensor:
        """The fitted valve delay, in 20 ms steps (0 without ``valve_delay``)."""
        return torch.sigmoid(self.delay_raw) if self.valve_delay else self.log_mc.new_zeros(())

    def pressures(self, obs: torch.Tensor, nxt: torch.Tensor, u: torch.Tensor, u_prev: torch.Tensor | None = None
                  ) -> torch.Tensor:
        """Wheel pressures at t+1 ``(B, 4)`` (MPa) from those at t in ``obs (B, 18)``, the valve codes ``u (B, 4)``
        applied over the step and the pedal force at t+1 in ``nxt`` (the hydraulics in the module docstring);
        with ``valve_delay`` and ``u_prev (B, 4)`` the previous codes act over the delay's share of the step."""
        gain, preload, p_max = self.mc0 * _gain(self.log_mc)
        k = (self.orifice0 * _gain(self.log_orifice))[AXLE.to(obs.device)]  # (4, 3)
        late = self.delay() * self.substeps if self.valve_delay and u_prev is not None else None
        return hydraulics.pressures(obs[:, I_P].clamp_min(0.0),  # a real sensor can read a little below 0
                                    hydraulics.master(nxt[:, I_FB], gain, preload, p_max), k, u, self.substeps,
                                    DT_CONTROL / self.substeps, u_prev, late)
