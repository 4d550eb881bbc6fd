"""The signal map: which DBC signal carries each canonical channel, in which unit, with which sign.

A YAML file (``data/dbc/signals.yaml`` for our test car) with ``dbc``, ``vehicle``, ``channels`` and
``integrity``. Each channel entry::

    yaw_rate: {message: ESP_02, signal: ESP_Gierrate, unit: deg/s,
               sign: {signal: ESP_VZ_Gierrate, negative_when: 1}, factor: 1.0, offset: 0.0}

``unit`` is the signal's unit as the DBC scales it (any unit of the same quantity as the channel; see
``UNIT_TO_CONTRACT``; ``as_is`` for a proxy that ``factor``/``offset`` convert); ``sign`` (optional) takes the
sign from another signal of the same message;
``factor``/``offset`` (optional) apply after the unit conversion: ``channel = sign * (value * k_unit) * factor +
offset``. ``integrity`` names per message the rolling-counter and checksum signals and the algorithm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from cantools.database.can import Database

from pipeline.contract import UNITS

# (signal unit, contract unit) -> multiplier. Same-unit pairs are implicit.
UNIT_TO_CONTRACT: dict[tuple[str, str], float] = {
    ("m/s", "km/h"): 3.6,
    ("mph", "km/h"): 1.609344,
    ("g", "m/s^2"): 9.80665,
    ("deg/s", "rad/s"): 0.017453292519943295,
    ("deg", "rad"): 0.017453292519943295,
    ("bar", "MPa"): 0.1,
    ("kPa", "MPa"): 0.001,
    ("kN", "N"): 1000.0,
}
INTEGRITY_ALGORITHMS = ("crc8_j1850",)
AS_IS = "as_is"
"""Unit of a proxy signal: no conversion, ``factor``/``offset`` alone make the channel (e.g. pedal force from
master-cylinder pressure on a car that does not log the pedal)."""
SEGMENTATION_CHANNELS = ("v", "f_brake")


@dataclass(frozen=True)
class ChannelSource:
    """Where one canonical channel comes from."""

    channel: str
    message: str
    signal: str
    unit: str
    factor: float = 1.0
    offset: float = 0.0
    sign_signal: str | None = None
    sign_negative_when: int = 1

    @property
    def scale(self) -> float:
        """Multiplier from the signal's physical value to the channel's unit, factor included."""
        target = UNITS[self.channel]
        k = 1.0 if self.unit in (target, AS_IS) else UNIT_TO_CONTRACT.get((self.unit, target))
        if k is None:
            raise ValueError(f"channel {self.channel}: no conversion from {self.unit!r} to {target!r}; known: "
                             f"{sorted(u for u, t in UNIT_TO_CONTRACT if t == target)}")
        return k * self.factor

    def to_channel(self, value: float | np.ndarray, sign_value: float | np.ndarray | None = None) -> np.ndarray:
        """Channel values (contract unit) from the signal's physical values (and the sign signal's values)."""
        v = np.asarray(value, dtype=np.float64) * self.scale
        if sign_value is not None:
            v = np.where(np.asarray(sign_value) == self.sign_negative_when, -v, v)
        return v + self.offset

    def from_channel(self, x: float) -> tuple[float, int | None]:
        """Signal physical value (and sign signal value, if any) that encodes channel value ``x``."""
        y = (x - self.offset) / self.scale
        if self.sign_signal is None:
            return y, None
        return abs(y), self.sign_negative_when if y < 0 else 1 - self.sign_negative_when


@dataclass(frozen=True)
class Integrity:
    """Counter and checksum signals of one safety message."""

    message: str
    counter: str | None
    checksum: str | None
    algorithm: str = "crc8_j1850"


@dataclass(frozen=True)
class SignalMap:
    """A vehicle's mapping from its DBC onto the canonical channels."""

    vehicle: str
    dbc: str | None
    channels: dict[str, ChannelSource]
    integrity: dict[str, Integrity] = field(default_factory=dict)
    source: Path | None = None

    @property
    def dbc_path(self) -> Path | None:
        """The DBC named by the map, relative to the map's folder."""
        if self.dbc is None:
            return None
        return (self.source.parent if self.source else Path()) / self.dbc

    def messages(self) -> list[str]:
        """Names of the messages that carry mapped channels."""
        return sorted({s.message for s in self.channels.values()})

    def validate(self, db: Database) -> None:
        """Check that every named message and signal exists in ``db``; raise one error listing all problems."""
        problems = [f"channel {c!r} must be mapped: brake applications are found with v and f_brake"
                    for c in SEGMENTATION_CHANNELS if c not in self.channels]
        for src in self.channels.values():
            sigs = [src.signal] + ([src.sign_signal] if src.sign_signal else [])
            try:
                msg = db.get_message_by_name(src.message)
            except KeyError:
                problems.append(f"{src.channel}: message {src.message!r} not in the DBC")
                continue
            names = {s.name for s in msg.signals}
            problems += [f"{src.channel}: signal {s!r} not in message {src.message}" for s in sigs if s not in names]
            try:
                _ = src.scale
            except ValueError as exc:
                problems.append(str(exc))
        for it in self.integrity.values():
            try:
                names = {s.name for s in db.get_message_by_name(it.message).signals}
            except KeyError:
                problems.append(f"integrity: message {it.message!r} not in the DBC")
                continue
            problems += [f"integrity {it.message}: signal {s!r} missing" for s in (it.counter, it.checksum)
                         if s and s not in names]
            if it.algorithm not in INTEGRITY_ALGORITHMS:
                problems.append(f"integrity {it.message}: unknown algorithm {it.algorithm!r}")
        if problems:
            raise ValueError("signal map does not fit the DBC:\n  " + "\n  ".join(problems))


def load_signal_map(path: str | Path) -> SignalMap:
    """Read a signal-map YAML; unknown channels or missing keys give an error naming the entry."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"signal map not found: {path}")
    doc = yaml.safe_load(path.read_text()) or {}
    channels = {}
    for name, entry in (doc.get("channels") or {}).items():
        if name not in UNITS or name == "t":
            raise ValueError(f"{path}: {name!r} is not a canonical channel of the data contract")
        missing = [k for k in ("message", "signal", "unit") if k not in entry]
        if missing:
            raise ValueError(f"{path}: channel {name!r} lacks {', '.join(missing)}")
        sign = entry.get("sign") or {}
        channels[name] = ChannelSource(name, entry["message"], entry["signal"], entry["unit"],
                                       float(entry.get("factor", 1.0)), float(entry.get("offset", 0.0)),
                                       sign.get("signal"), int(sign.get("negative_when", 1)))
    integrity = {m: Integrity(m, e.get("counter"), e.get("checksum"), e.get("algorithm", "crc8_j1850"))
                 for m, e in (doc.get("integrity") or {}).items()}
    return SignalMap(doc.get("vehicle", "unknown"), doc.get("dbc"), channels, integrity, path)
