"""The onboard controller's watchdog: which cycles the policy may command, and why not.

Pure state machine, one ``step`` per 20 ms control cycle with that cycle's faults (stale signals, rejected
frames, invalid policy output, the previous cycle's overrun). Any fault switches to the safe mode in the same
cycle; control returns to the policy only after ``recover_cycles`` consecutive fault-free cycles. It starts in
the safe mode (no complete observation yet).

Safe mode (documented choice): the controller sends code 3 (no pressure control) on every wheel with
``ValveCmd_Mode = 2``, which tells the HCU to brake with its built-in production-style ABS (the ``abs`` baseline
on the HCU's own, hard-wired wheel-speed sensors). Code 3 alone would be the car's base brakes, which lock the
wheels in an emergency stop (``no_control`` locks in every scenario of the evaluation); an ``abs`` inside this
controller would read the same stale or corrupt inputs that caused the fault. The HCU also brakes with its ABS by itself
when no valid command frame arrives for 2 cycles, so the car keeps ABS braking even if this computer dies.
"""

from __future__ import annotations

from dataclasses import dataclass, field

ACTIVE, SAFE_MODE = "active", "safe_mode"  #: the policy commands / the safe mode (the HCU's ABS) brakes


@dataclass
class Watchdog:
    recover_cycles: int = 20  #: consecutive good cycles before the policy commands again (the controller: h)
    mode: str = SAFE_MODE
    good: int = 0
    events: list[dict] = field(default_factory=list)  #: transitions: cycle, time, mode, reasons

    def __post_init__(self) -> None:
        if self.recover_cycles < 1:
            raise ValueError("recover_cycles must be >= 1")
        self.events.append({"cycle": 0, "t": 0.0, "mode": self.mode, "reasons": ["start-up"]})

    def step(self, cycle: int, t: float, faults: list[str]) -> str:
        """The mode of this cycle given its faults."""
        if faults:
            self.good = 0
            if self.mode != SAFE_MODE:
                self.events.append({"cycle": cycle, "t": t, "mode": SAFE_MODE, "reasons": sorted(set(faults))})
            self.mode = SAFE_MODE
            return self.mode
        self.good += 1
        if self.mode == SAFE_MODE and self.good >= self.recover_cycles:
            self.mode = ACTIVE
            self.events.append({"cycle": cycle, "t": t, "mode": ACTIVE,
                                "reasons": [f"{self.recover_cycles} good cycles"]})
        return self.mode
