"""Braking controllers of the simulator: ``no_control``, the paper's ``rule``, ``random``, ``random_hold`` (random
codes held 0.1–0.5 s per wheel), ``random_hold_all`` (the same, one draw for all four wheels) and a Bosch-style
``abs``.

Every controller sees only what the car's computer sees: the measured 50 Hz observation ``(B, 18)`` in contract
channel order, and answers valve codes ``(B, 4)``. The learned policy plugs in through the same interface.
"""

from __future__ import annotations

from pipeline.sim.controllers.abs import AbsController, AbsParams
from pipeline.sim.controllers.base import (
    Controller,
    NoControl,
    RandomController,
    RandomHoldAllController,
    RandomHoldController,
    RuleController,
)

CONTROLLERS: dict[str, type[Controller]] = {
    "no_control": NoControl,
    "rule": RuleController,
    "random": RandomController,
    "random_hold": RandomHoldController,
    "random_hold_all": RandomHoldAllController,
    "abs": AbsController,
}


def make_controller(name: str) -> Controller:
    """A fresh controller by name, with a clear error listing the known ones."""
    try:
        return CONTROLLERS[name]()
    except KeyError:
        raise KeyError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}") from None


__all__ = ["CONTROLLERS", "AbsController", "AbsParams", "Controller", "NoControl", "RandomController",
           "RandomHoldAllController", "RandomHoldController", "RuleController", "make_controller"]
