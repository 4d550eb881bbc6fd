"""Software in the loop: the simulator plays the car and its HCU on a python-can bus, the onboard controller
(:mod:`pipeline.deploy.onboard`) answers over the same bus, and the braking run is scored like the evaluation.

The rig publishes the simulator's measured 10 ms samples as the DBC's sensor frames at their own periods and
phases (the same encoder that writes the test-track logs), and plays the HCU: it takes each valve-command frame
that passes its checksum and rolling counter; with ``ValveCmd_Mode = 2`` (the controller's safe mode), or no valid
command for ``HCU_TIMEOUT_CYCLES``, it brakes with its built-in ABS (the ``abs`` baseline on its hard-wired
sensors — the simulator's own measured observation); a command missing for fewer cycles keeps the last one.

Stepped (default): one controller cycle per 20 ms simulation step, in order, deterministic (no wall-clock cycle
budget: the ``overrun`` fault injects one). Real time
(``realtime=True``): the controller runs in its own thread on the wall clock, the rig paces the simulation to it.
Faults (:class:`Fault`) are injected into what the controller receives.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from pipeline.canbus.build import decode_context
from pipeline.canbus.encode import SAMPLE_PERIOD, message_plans
from pipeline.contract import ACTION_CHANNELS, DT_CONTROL, OBS_CHANNELS, Valve
from pipeline.deploy.frames import COMMAND_MESSAGE, MODE_SAFE, MODE_SIGNAL, LiveDecoder
from pipeline.deploy.onboard import OnboardController
from pipeline.sim.controllers import make_controller
from pipeline.sim.controllers.base import Controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import EpisodeSpec
from pipeline.sim.simulator import TRUTH_CHANNELS, BrakingSim, SimConfig

HCU_TIMEOUT_CYCLES = 2
FAULT_KINDS = ("drop", "checksum", "nan", "silence", "controller_dead", "overrun")
I_PM = TRUTH_CHANNELS.index("pm")
I_V = OBS_CHANNELS.index("v")


@dataclass(frozen=True)
class Fault:
    """A fault in ``[start_s, end_s)`` of simulation time: ``drop`` frames of ``messages``, corrupt their
    ``checksum``, send an implausible ground speed (``nan``: the signal's not-available value, 655.35 km/h),
    ``silence`` every sensor frame, ``controller_dead`` (the controller sends nothing), or ``overrun`` (the
    controller's cycle budget drops below the time its cycles take, as on a slowed-down computer)."""

    kind: str
    start_s: float = 0.0
    end_s: float = math.inf
    messages: tuple[str, ...] = ("WHEEL_SPEED_FRONT",)

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; known: {', '.join(FAULT_KINDS)}")
        if self.end_s <= self.start_s:
            raise ValueError(f"fault {self.kind}: end_s must be after start_s")

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s

    @classmethod
    def parse(cls, text: str) -> Fault:
        """``kind[:start[:end[:MSG+MSG]]]``, e.g. ``drop:1.0:inf:WHEEL_SPEED_FRONT``."""
        parts = text.split(":")
        kw = {"kind": parts[0]}
        if len(parts) > 1 and parts[1]:
            kw["start_s"] = float(parts[1])
        if len(parts) > 2 and parts[2]:
            kw["end_s"] = float(parts[2])
        if len(parts) > 3 and parts[3]:
            kw["messages"] = tuple(parts[3].split("+"))
        return cls(**kw)


class SilRig(Controller):
    """The car's side of the bus, as a controller of the simulator: each ``act`` publishes the frames of the last
    20 ms, lets the onboard controller answer (stepped mode), and returns what the HCU does with the answer."""

    name = "sil"

    def __init__(self, sim: BrakingSim, bus: can.BusABC, db, smap, faults: tuple[Fault, ...] = (),
                 controller_cycle=None, realtime: bool = False) -> None:
        self.sim, self.bus, self.faults, self.cycle, self.realtime = sim, bus, faults, controller_cycle, realtime
        self.plans = [p for p in message_plans(db, smap) if p.name != COMMAND_MESSAGE]
        protected = {p.name for p in self.plans if p.integrity and p.integrity.checksum}
        for f in faults:
            if f.kind in ("drop", "checksum") and not set(f.messages) <= ({p.name for p in self.plans}
                                                                          if f.kind == "drop" else protected):
                raise ValueError(f"fault {f.kind}: messages must be sensor messages"
                                 f"{' with a checksum' if f.kind == 'checksum' else ''}, got {f.messages}")
        self.hcu = LiveDecoder(db, smap, ACTION_CHANNELS, extra=(MODE_SIGNAL,))
        self.abs = make_controller("abs")

    def reset(self, seeds: np.ndarray) -> None:
        super().reset(seeds)
        self.abs.reset(seeds)
        self.k, self.last_ok, self.mode = 0, -1, None
        self.u = np.full(4, int(Valve.NO_CONTROL), dtype=np.int64)
        self.sent = {p.name: 0 for p in self.plans}
        self.hcu_safe_mode = np.zeros(0, dtype=bool)
        self.applied: list[np.ndarray] = []
        self.t0 = time.time()

    def _stamp(self, t: float) -> float:
        return self.t0 + t if self.realtime else t

    def _publish(self, t: float) -> None:
        """Every sensor frame sent in ``[t - 20 ms, t)``, faults applied: a frame sent at ``t`` itself reaches the
        cycle at ``t + 20 ms``, as on a real bus (and as the decoder's grid holds it)."""
        lo = t - DT_CONTROL
        for plan in self.plans:
            n0 = max(math.ceil((lo - plan.phase) / plan.period - 1e-9), 0)
            n1 = math.ceil((t - plan.phase) / plan.period - 1e-9) - 1
            for n in range(n0, n1 + 1):
                ts = plan.phase + n * plan.period
                i = min(int(ts / SAMPLE_PERIOD + 1e-9), len(self.sim.frames) - 1)
                frame = self.sim.frames[i][0].copy()
                on = [f for f in self.faults if f.active(ts)]
                if any(f.kind == "silence" or (f.kind == "drop" and plan.name in f.messages) for f in on):
                    continue
                if any(f.kind == "nan" for f in on):
                    frame[I_V] = 1e9  # saturates to the signal's maximum, its "not available" value
                data = plan.encode(n, frame, self.u, {"master_pressure": float(self.sim.truth[i][0, I_PM])})
                if any(f.kind == "checksum" and plan.name in f.messages for f in on):
                    plan.corrupt(data)
                self.bus.send(can.Message(timestamp=self._stamp(ts), arbitration_id=plan.msg.frame_id,
                                          data=bytes(data), is_extended_id=plan.msg.is_extended_frame))

    def act(self, obs: np.ndarray) -> np.ndarray:
        t = self.k * DT_CONTROL
        if self.realtime:
            time.sleep(max(self.t0 + t - time.time(), 0.0))
        self._publish(t)
        dead = any(f.kind == "controller_dead" and f.active(t) for f in self.faults)
        if self.cycle is not None and not dead:
            self.cycle(t)
        u_abs = self.abs.act(obs)[0]  # the HCU's own ABS runs every cycle, so it is settled when it takes over
        fresh = False
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            if self.hcu.feed(msg):
                self.last_ok, self.mode, fresh = self.k, int(self.hcu.extra.get(MODE_SIGNAL, 0)), True
                codes = self.hcu.values.astype(np.int64)
        self.hcu.take_faults()
        # the HCU stays on its ABS from a safe-mode frame until a valid frame asks otherwise, or on a timeout
        safe = self.mode == MODE_SAFE or self.k - self.last_ok > HCU_TIMEOUT_CYCLES
        if safe:
            self.u = u_abs
        elif fresh:
            self.u = codes
        self.hcu_safe_mode = np.append(self.hcu_safe_mode, safe)
        self.k += 1
        return self.u[None].copy()


def _first_safe_mode_after_start(fb: np.ndarray) -> float | None:
    """Time (s) of the HCU's first safe-mode cycle (braking with its ABS) after the controller first had control
    (start-up excluded)."""
    ok = np.flatnonzero(~fb)
    later = np.flatnonzero(fb[ok[0]:]) + ok[0] if len(ok) else np.array([], dtype=np.int64)
    return float(later[0] * DT_CONTROL) if len(later) else None


def run_sil(bundle: str | Path, spec: EpisodeSpec, faults: tuple[Fault, ...] = (), runtime: str = "onnx",
            log: str | Path | None = None, realtime: bool = False, config: SimConfig | None = None,
            keep_latency: bool = False, unverified: bool = False) -> dict:
    """One braking run of ``spec`` with the bundle's controller on a virtual bus; metrics, controller summary,
    the HCU's time in the safe mode (braking with its own ABS) and per-cycle flags (and every cycle's latency, s,
    with ``keep_latency``). The bundle must trace to its registered version unless ``unverified``
    (``OnboardController``)."""
    if realtime and any(f.kind in ("controller_dead", "overrun") for f in faults):
        raise ValueError("controller_dead and overrun faults need the stepped rig (not --realtime)")
    channel = f"sil-{uuid.uuid4().hex[:8]}"
    car_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=not realtime)
    ctl_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=not realtime)
    ctl = None
    try:
        ctl = OnboardController(bundle, ctl_bus, runtime=runtime, log=log, unverified=unverified)

        def cycle(t: float) -> None:
            # stepped, the rig waits for each cycle: no wall-clock budget (a loaded machine would overrun it and
            # change the run), except where an overrun fault asks for one that every cycle exceeds
            ctl.budget_s = 0.0 if any(f.kind == "overrun" and f.active(t) for f in faults) else math.inf
            ctl.cycle(t)

        db, smap, _, _ = decode_context(str(Path(bundle) / ctl.manifest["dbc"]),
                                        str(Path(bundle) / ctl.manifest["signal_map"]))
        sim = BrakingSim(config)
        stop = threading.Event()
        rig = SilRig(sim, car_bus, db, smap, faults, None if realtime else cycle, realtime)
        thread = None
        if realtime:
            thread = threading.Thread(target=ctl.run, kwargs={"stop": stop}, daemon=True)
            thread.start()
        try:
            trace = run_episodes([spec], rig, sim=sim)
        finally:
            stop.set()
            if thread:
                thread.join()  # its loop checks ``stop`` every cycle
    finally:
        summary = ctl.close() if ctl else None  # the log is complete up to where the run stopped
        car_bus.shutdown()
        ctl_bus.shutdown()
    fb = rig.hcu_safe_mode
    return {"metrics": trace.metrics(0).as_dict(), "controller": summary,
            "hcu_safe_mode_s": float(fb.sum() * DT_CONTROL),
            "hcu_safe_mode_from_s": _first_safe_mode_after_start(fb),
            "ends_in_safe_mode": bool(fb[-1]) if len(fb) else False, "hcu_safe_mode_cycles": fb, "trace": trace,
            **({"latency": list(ctl.latency)} if keep_latency else {})}
