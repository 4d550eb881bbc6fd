"""The signal map: which DBC signal carries each canonical channel, in which unit, with which sign.

A YAML file (``data/dbc/signals.yaml`` for our test car) with ``dbc``, ``vehicle``, ``channels``, and optionally
``integrity``, ``messages`` (period overrides) and ``vehicle_params`` (``steering_ratio``, ``wheelbase_m`` in m:
the report's expected yaw rate); any other top-level key is an error. ``dbc`` is resolved relative to **the
map's own folder** (an absolute path works too; the command line's ``--dbc`` replaces it). Each channel entry::

    yaw_rate: {message: ESP_02, signal: ESP_Gierrate, unit: deg/s,
               sign: {signal: ESP_VZ_Gierrate, negative_when: 1}, factor: 1.0, offset: 0.0}
    steer:    {message: STEER_ANGLE_SENSOR, signals: [STEER_ANGLE, STEER_FRACTION], unit: deg}
    az:       {message: IMU, signal: AccZ, unit: m/s^2, offset: -9.80665}
    ay:       {message: IMU, signal: AccY, unit: m/s^2, invert: true}

``unit`` is the signal's unit as the DBC scales it (any unit of the same quantity as the channel; see
``UNIT_TO_CONTRACT``; ``as_is`` for a proxy that ``factor``/``offset`` convert). ``signals`` (instead of
``signal``) sums several signals of the same message before the conversion: a coarse angle plus its fine
fraction; the encoder splits a value back, the first signals taking whole multiples of their DBC resolution.
``sign`` (optional) takes the sign from another signal of the same message; ``invert: true`` flips it (a sensor
axis pointing the other way); ``factor``/``offset`` apply after the unit conversion::

    channel = sign * (sum of the signals' physical values) * k_unit * factor * (-1 if invert) + offset

Axes and signs are the data contract's (:mod:`pipeline.contract`: ISO 8855, ``az`` gravity-compensated), checked
on a decoded log by :mod:`pipeline.canbus.axes`.

``integrity`` names per message the rolling-counter and checksum signals and the algorithm with its options
(``data_id``, ``add_length``, ``add_id``, ``counter_modulo``); see :mod:`pipeline.canbus.e2e` for the schemes.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from cantools.database.can import Database

from pipeline.canbus.e2e import Integrity, integrity_problems
from pipeline.contract import UNITS, G

# (signal unit, contract unit) -> multiplier. Same-unit pairs are implicit.
UNIT_TO_CONTRACT: dict[tuple[str, str], float] = {
    ("m/s", "km/h"): 3.6, ("mph", "km/h"): 1.609344, ("g", "m/s^2"): G, ("deg/s", "rad/s"): np.pi / 180,
    ("deg", "rad"): np.pi / 180, ("bar", "MPa"): 0.1, ("kPa", "MPa"): 0.001, ("kN", "N"): 1000.0,
}
AS_IS = "as_is"
"""Unit of a proxy signal: no conversion, ``factor``/``offset`` alone make the channel (e.g. pedal force from
master-cylinder pressure on a car that does not log the pedal)."""
SEGMENTATION_CHANNELS = ("v", "f_brake")
MAP_KEYS = ("dbc", "vehicle", "vehicle_params", "channels", "integrity", "messages")  #: a map's top-level keys
VEHICLE_PARAMS = ("steering_ratio", "wheelbase_m")  #: ``vehicle_params`` keys: N_s (-) and L (m)


@dataclass(frozen=True)
class ChannelSource:
    """Where one canonical channel comes from."""

    channel: str
    message: str
    signals: tuple[str, ...]  #: one signal, or several of the same message whose physical values are summed
    unit: str
    factor: float = 1.0
    offset: float = 0.0  #: added last, in the channel's unit (e.g. -9.80665 m/s^2 for a raw IMU's az)
    sign_signal: str | None = None
    sign_negative_when: int = 1
    invert: bool = False  #: the sensor's axis points the other way: the channel is the value times -1

    @property
    def signal(self) -> str:
        """The signal's name (the names joined with ``+`` for a combined channel; for messages, not look-ups)."""
        return "+".join(self.signals)

    @cached_property
    def scale(self) -> float:
        """Multiplier from the signal's physical value to the channel's unit, factor included."""
        target = UNITS[self.channel]
        k = 1.0 if self.unit in (target, AS_IS) else UNIT_TO_CONTRACT.get((self.unit, target))
        if k is None:
            raise ValueError(f"channel {self.channel}: no conversion from {self.unit!r} to {target!r}; known: "
                             f"{sorted(u for u, t in UNIT_TO_CONTRACT if t == target)}")
        return k * self.factor * (-1.0 if self.invert else 1.0)

    def to_channel(self, value: float | np.ndarray, sign_value: float | np.ndarray | None = None) -> np.ndarray:
        """Channel values (contract unit) from the signal's physical values (their sum for a combined channel)
        and the sign signal's values."""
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

    def split(self, y: float, steps: tuple[float, ...]) -> list[float]:
        """Physical values of :attr:`signals` that sum to ``y``: each but the last takes the multiple of its DBC
        resolution (``steps``) nearest to what is left, the last takes the rest (a coarse angle and its fraction)."""
        parts = []
        for step in steps[:-1]:
            parts.append(round(y / step) * step)
            y -= parts[-1]
        return [*parts, y]


@dataclass(frozen=True)
class SignalMap:
    """A vehicle's mapping from its DBC onto the canonical channels."""

    vehicle: str
    dbc: str | None
    channels: dict[str, ChannelSource]
    integrity: dict[str, Integrity] = field(default_factory=dict)
    source: Path | None = None
    periods_ms: dict[str, float] = field(default_factory=dict)  #: ``messages: {NAME: {period_ms: ..}}`` (ms)
    vehicle_params: dict[str, float] = field(default_factory=dict)  #: the given ones of ``VEHICLE_PARAMS`` (-, m)

    @property
    def dbc_path(self) -> Path | None:
        """The DBC named by the map, resolved relative to the map's folder; an error says where it looked."""
        if self.dbc is None:
            return None
        folder = self.source.parent if self.source else Path()
        path = folder / self.dbc
        if not path.is_file():
            raise FileNotFoundError(f"DBC {self.dbc!r} of signal map {self.source} not found: it is resolved relative "
                                    f"to the map's folder {folder.resolve()} (-> {path}); fix dbc: in the map or "
                                    f"pass --dbc PATH")
        return path

    def messages(self) -> list[str]:
        """Names of the messages that carry mapped channels."""
        return sorted({s.message for s in self.channels.values()})

    def validate(self, db: Database, require: tuple[str, ...] = SEGMENTATION_CHANNELS) -> None:
        """Check that every named message and signal exists in ``db`` and that the channels ``require`` are
        mapped; raise one error listing all problems."""
        problems = [f"channel {c!r} must be mapped: brake applications are found with v and f_brake"
                    for c in require if c not in self.channels]
        in_dbc = {m.name for m in db.messages}
        problems += [f"messages: {m!r} not in the DBC" for m in self.periods_ms if m not in in_dbc]
        for src in self.channels.values():
            sigs = [*src.signals] + ([src.sign_signal] if src.sign_signal else [])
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
                problems += integrity_problems(it, db.get_message_by_name(it.message))
            except KeyError:
                problems.append(f"integrity: message {it.message!r} not in the DBC")
        if problems:
            raise ValueError("signal map does not fit the DBC:\n  " + "\n  ".join(problems))


def load_signal_map(path: str | Path) -> SignalMap:
    """Read a signal-map YAML; an unknown top-level key or channel, or a missing key, gives a one-line error
    naming the entry."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"signal map not found: {path}")
    doc = yaml.safe_load(path.read_text()) or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: a signal map is a mapping with {', '.join(MAP_KEYS)}")
    unknown = sorted(map(str, set(doc) - set(MAP_KEYS)))
    if unknown:
        raise ValueError(f"{path}: unknown top-level key(s) {', '.join(unknown)}; known: {', '.join(MAP_KEYS)}")
    channels = {name: _channel(path, name, entry) for name, entry in (doc.get("channels") or {}).items()}
    try:
        integrity = {m: _integrity(m, e or {}) for m, e in (doc.get("integrity") or {}).items()}
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return SignalMap(doc.get("vehicle", "unknown"), doc.get("dbc"), channels, integrity, path,
                     _periods_ms(doc.get("messages") or {}, path),
                     _vehicle_params(doc.get("vehicle_params"), path))


def _positive(x: Any) -> bool:
    """A positive int or float (a bool is neither)."""
    return isinstance(x, int | float) and not isinstance(x, bool) and x > 0


def _vehicle_params(vp: Any, path: Path) -> dict[str, float]:
    """``vehicle_params: {steering_ratio: 13.5, wheelbase_m: 2.7}`` (either may be left out) -> floats (-, m)."""
    if vp is not None and (not isinstance(vp, dict) or set(vp) - set(VEHICLE_PARAMS)):
        raise ValueError(f"{path}: vehicle_params: expected a mapping with {', '.join(VEHICLE_PARAMS)}; got {vp!r}")
    bad = [k for k, x in (vp or {}).items() if not _positive(x)]
    if bad:
        raise ValueError(f"{path}: vehicle_params: {', '.join(bad)} must be a positive number")
    return {k: float(x) for k, x in (vp or {}).items()}


def _periods_ms(messages: dict, path: Path) -> dict[str, float]:
    """``messages: {NAME: {period_ms: 20}}`` -> ``{NAME: 20.0}``; a clear error on anything else."""
    out = {}
    for name, entry in messages.items():
        ms = entry.get("period_ms") if isinstance(entry, dict) else None
        if not _positive(ms):
            raise ValueError(f"{path}: messages.{name} needs period_ms: a positive number of milliseconds")
        out[name] = float(ms)
    return out


CHANNEL_KEYS = ("message", "signal", "signals", "unit", "factor", "offset", "sign", "invert")


def _channel(path: Path, name: str, entry: dict[str, Any]) -> ChannelSource:
    """One channel entry of a map; errors name the file and the channel."""
    if name not in UNITS or name == "t":
        raise ValueError(f"{path}: {name!r} is not a canonical channel of the data contract")
    unknown = sorted(set(entry) - set(CHANNEL_KEYS))
    if unknown:
        raise ValueError(f"{path}: channel {name!r} has unknown key(s) {', '.join(unknown)}; known: "
                         f"{', '.join(CHANNEL_KEYS)}")
    if ("signal" in entry) == ("signals" in entry):
        raise ValueError(f"{path}: channel {name!r} needs exactly one of signal (one name) or signals (a list)")
    missing = [k for k in ("message", "unit") if k not in entry]
    if missing:
        raise ValueError(f"{path}: channel {name!r} lacks {', '.join(missing)}")
    signals = entry.get("signals", [entry.get("signal")])
    if not isinstance(signals, list) or not signals or not all(isinstance(x, str) for x in signals):
        raise ValueError(f"{path}: channel {name!r}: signals must be a list of signal names")
    sign = entry.get("sign") or {}
    return ChannelSource(name, entry["message"], tuple(signals), entry["unit"], float(entry.get("factor", 1.0)),
                         float(entry.get("offset", 0.0)), sign.get("signal"), int(sign.get("negative_when", 1)),
                         bool(entry.get("invert", False)))


def _integrity(message: str, entry: dict[str, Any]) -> Integrity:
    """An :class:`Integrity` from a signal map's entry; unknown keys give an error naming them."""
    known = {f.name for f in fields(Integrity)} - {"message"}
    unknown = sorted(set(entry) - known)
    if unknown:
        raise ValueError(f"integrity {message}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    did = entry.get("data_id")
    kw = dict(entry, data_id=tuple(int(d) for d in did) if isinstance(did, list | tuple) else did)
    return Integrity(message, entry.get("counter"), entry.get("checksum"),
                     **{k: v for k, v in kw.items() if k not in ("counter", "checksum")})
