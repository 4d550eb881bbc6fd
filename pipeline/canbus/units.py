"""Units of a signal map's channels: their spellings (``kph``, ``m/s2``, ``°/s``, VW's ``Unit_KiloMeterPerHour``),
the conversions to the data contract's units, and the check of a map's ``unit`` against the DBC signal's own.

A map's ``unit`` says in which unit the DBC scales the signal; the decoder converts it to the contract's unit of the
channel (:data:`pipeline.contract.UNITS`). A map that says ``mph`` for a signal the DBC scales in km/h would turn
every speed 1.6 times too fast without a sound, so :func:`dbc_unit_problem` compares the two.
"""

from __future__ import annotations

import numpy as np

from pipeline.contract import UNITS, G

AS_IS = "as_is"
"""Unit of a proxy signal: no conversion, ``factor``/``offset`` alone make the channel (e.g. pedal force from
master-cylinder pressure on a car that does not log the pedal)."""

# (signal unit, contract unit) -> multiplier. Same-unit pairs are implicit.
UNIT_TO_CONTRACT: dict[tuple[str, str], float] = {
    ("m/s", "km/h"): 3.6, ("mph", "km/h"): 1.609344,
    ("g", "m/s^2"): G,
    ("deg/s", "rad/s"): np.pi / 180, ("deg", "rad"): np.pi / 180,
    ("bar", "MPa"): 0.1, ("kPa", "MPa"): 0.001, ("Pa", "MPa"): 1e-6, ("psi", "MPa"): 0.006894757293168361,
    ("kN", "N"): 1000.0, ("daN", "N"): 10.0, ("lbf", "N"): 4.4482216152605,
}

_SPELLINGS: dict[str, tuple[str, ...]] = {  # unit -> other ways DBCs and maps write it (compared lower-case)
    "km/h": ("kph", "kmh", "km/hr", "kmph", "Unit_KiloMeterPerHour"),
    "m/s": ("mps", "m/sec", "Unit_MeterPerSecon"),
    "mph": ("mi/h", "Unit_MilesPerHour", "Unit_MilePerHour"),
    "m/s^2": ("m/s2", "m/s²", "m/s/s", "m/sec^2", "m/sec2", "Unit_MeterPerSeconSquar"),
    "g": ("Unit_ForceOfGravi",),
    "rad/s": ("rad/sec", "Unit_RadianPerSecon"),
    "deg/s": ("°/s", "deg/sec", "dps", "degree/s", "Unit_DegreOfArcPerSecon"),
    "rad": ("radian", "Unit_Radian"),
    "deg": ("°", "degree", "degrees", "Unit_DegreOfArc"),
    "MPa": ("Unit_MegaPascal",),
    "bar": ("Unit_Bar",),
    "kPa": ("Unit_KiloPascal",),
    "Pa": ("Unit_Pascal",),
    "N": ("Unit_Newton",),
    "s": ("sec", "Unit_Secon"),
}
UNIT_SPELLINGS: dict[str, str] = {
    **{alias.lower(): unit for unit, aliases in _SPELLINGS.items() for alias in aliases},
    **{u.lower(): u for pair in UNIT_TO_CONTRACT for u in pair}, **{u.lower(): u for u in UNITS.values()},
}
"""Any known spelling (lower-case) -> the unit's name in :data:`UNIT_TO_CONTRACT` and the contract."""


def canonical_unit(unit: str) -> str | None:
    """The unit's name in :data:`UNIT_TO_CONTRACT` (``Unit_KiloMeterPerHour`` -> ``km/h``), ``None`` if unknown."""
    return UNIT_SPELLINGS.get(unit.strip().lower())


def to_contract(unit: str, channel: str) -> float:
    """Multiplier from a value in ``unit`` to the contract's unit of ``channel``; an error names the known ones."""
    target = UNITS[channel]
    if unit == AS_IS:
        return 1.0
    u = canonical_unit(unit)
    k = 1.0 if u == target else UNIT_TO_CONTRACT.get((u, target))
    if k is None:
        raise ValueError(f"channel {channel}: no conversion from {unit!r} to {target!r}; known: "
                         f"{sorted({target, *(s for s, t in UNIT_TO_CONTRACT if t == target)})}")
    return k


def dbc_unit_problem(channel: str, map_unit: str, signal: str, dbc_unit: str | None) -> tuple[str | None, str | None]:
    """``(problem, note)`` of a map's ``unit`` for ``signal`` (``MESSAGE.SIGNAL``) whose DBC unit is ``dbc_unit``:
    a problem when both are known units and differ, a note when the DBC gives none or one not known here (the
    map's unit is then taken on trust). Proxies (``as_is``) and valve codes are not checked."""
    if map_unit == AS_IS or UNITS[channel] == "code":
        return None, None
    if not (dbc_unit or "").strip():
        return None, f"{channel} ({signal}: no unit in the DBC)"
    theirs, ours = canonical_unit(dbc_unit), canonical_unit(map_unit)
    if theirs is None or ours is None:
        return None, f"{channel} ({signal}: DBC unit {dbc_unit!r} not known here)"
    if theirs != ours:
        return (f"{channel}: the map says unit: {map_unit} but the DBC scales {signal} in {dbc_unit!r}; a map's unit "
                f"is the signal's as the DBC scales it (converted to the contract's {UNITS[channel]}): set unit: "
                f"{theirs}"), None
    return None, None
