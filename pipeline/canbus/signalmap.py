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

``unit`` is the signal's unit as the DBC scales it (any unit of the same quantity as the channel, see
:mod:`pipeline.canbus.units`; ``as_is`` for a proxy that ``factor``/``offset`` convert); :meth:`SignalMap.validate`
refuses a ``unit`` that disagrees with the DBC signal's own and warns where the DBC gives none to compare with.
``signals`` (instead of ``signal``) sums several signals of the same message; ``sign``, ``invert``, ``factor`` and
``offset``: :class:`pipeline.canbus.channel.ChannelSource`.

Axes and signs are the data contract's (:mod:`pipeline.contract`: ISO 8855, ``az`` gravity-compensated), checked
on a decoded log by :mod:`pipeline.canbus.axes`.

``integrity`` names per message the rolling-counter and checksum signals and the algorithm with its options
(``data_id``, ``add_length``, ``add_id``, ``counter_modulo``); see :mod:`pipeline.canbus.e2e` for the schemes.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from pipeline.canbus.channel import SIGN_KEYS, ChannelSource
from pipeline.canbus.e2e import Integrity, integrity_problems
from pipeline.canbus.units import dbc_unit_problem
from pipeline.contract import UNITS
from pipeline.schema import check, show
from pipeline.yamlfile import read_yaml

SEGMENTATION_CHANNELS = ("v", "f_brake")
MAP_KEYS = ("dbc", "vehicle", "vehicle_params", "channels", "integrity", "messages")  #: a map's top-level keys
VEHICLE_PARAMS = ("steering_ratio", "wheelbase_m")  #: ``vehicle_params`` keys: N_s (-) and L (m)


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
    def dbc_path(self) -> Path:
        """The DBC named by the map, resolved relative to the map's folder; an error says where it looked (or that
        the map names none)."""
        if self.dbc is None:
            raise FileNotFoundError(f"signal map {self.source} names no DBC: add dbc: FILE (relative to the map's "
                                    "folder) or pass --dbc PATH")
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

    def validate(self, db: Database, require: tuple[str, ...] = SEGMENTATION_CHANNELS) -> list[str]:
        """Check that every named message and signal exists in ``db``, that each channel's ``unit`` agrees with the
        DBC signal's and that the channels ``require`` are mapped; raise one error listing all problems. Returns
        (and warns about) the channels whose unit the DBC cannot confirm."""
        problems = [f"channel {c!r} must be mapped: brake applications are found with v and f_brake"
                    for c in require if c not in self.channels]
        problems += [] if self.channels else ["no channel is mapped (channels: is empty)"]
        notes: list[str] = []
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
            for s in (s for s in src.signals if s in names):
                problem, note = dbc_unit_problem(src.channel, src.unit, f"{src.message}.{s}",
                                                 msg.get_signal_by_name(s).unit)
                problems += [problem] if problem else []
                notes += [note] if note and note not in notes else []
            try:
                _ = src.scale
            except ValueError as exc:
                problems.append(str(exc))
        for it in self.integrity.values():
            try:
                problems += integrity_problems(it, db.get_message_by_name(it.message))
            except KeyError:
                problems.append(f"integrity: message {it.message!r} not in the DBC")
        where = self.source or "(built in code)"
        if problems:
            raise ValueError(f"signal map {where} does not fit the DBC:" + (
                f" {problems[0]}" if len(problems) == 1 else "".join(f"\n  {p}" for p in problems)))
        if notes:
            warnings.warn(f"signal map {where}: units taken on trust for {', '.join(notes)}", UnitWarning,
                          stacklevel=2)
        return notes


class UnitWarning(UserWarning):
    """A signal map's unit the DBC cannot confirm (it gives no unit, or one not known here)."""


def load_signal_map(path: str | Path) -> SignalMap:
    """Read a signal-map YAML; a syntax error (with its line), a document that is empty or not a mapping, an
    unknown top-level key or channel, a missing key, a value of the wrong type or a unit with no conversion to the
    contract's gives a one-line error naming the file and the entry."""
    path = Path(path)
    doc = read_yaml(path, "signal map")
    if not isinstance(doc, dict) or not doc:
        got = "it is empty" if not doc else f"not a {'list' if isinstance(doc, list) else 'single value'}"
        raise ValueError(f"{path}: a signal map is a mapping with {', '.join(MAP_KEYS)}; {got}")
    unknown = sorted(map(str, set(doc) - set(MAP_KEYS)))
    if unknown:
        raise ValueError(f"{path}: unknown top-level key(s) {', '.join(unknown)}; known: {', '.join(MAP_KEYS)}")
    for key, kind in (("vehicle", str), ("dbc", str), ("channels", dict), ("integrity", dict), ("messages", dict)):
        if doc.get(key) is not None and not isinstance(doc[key], kind):
            raise ValueError(f"{path}: {key} = {show(doc[key])}: must be "
                             f"{'a string' if kind is str else 'a mapping of NAME: {...} entries'}")
    channels = {name: _channel(path, name, entry) for name, entry in (doc.get("channels") or {}).items()}
    try:
        integrity = {m: _integrity(m, e or {}) for m, e in (doc.get("integrity") or {}).items()}
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return SignalMap(doc.get("vehicle") or "unknown", doc.get("dbc"), channels, integrity, path,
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
    if not isinstance(entry, dict):
        raise ValueError(f"{path}: channel {name!r} = {show(entry)}: must be a mapping with message, signal, unit")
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
    if not isinstance(sign, dict) or (sign and "signal" not in sign) or set(sign) - {"signal", "negative_when"}:
        raise ValueError(f"{path}: channel {name!r}: sign = {show(sign)}: must be a mapping with signal (and "
                         "negative_when: 0 or 1)")
    values = {"channel": name, "message": entry["message"], "signals": signals, "unit": entry["unit"],
              **{k: entry[k] for k in ("factor", "offset", "invert") if k in entry},
              **{f"sign_{k}": sign[k] for k in ("signal", "negative_when") if k in sign}}
    kwargs, problems = check(ChannelSource, values, f"channels.{name}", SIGN_KEYS)
    if problems:
        raise ValueError(f"{path}: {'; '.join(problems)}")
    src = ChannelSource(**kwargs)
    if src.factor == 0:
        raise ValueError(f"{path}: channels.{name}.factor = 0: must be a non-zero number (0 makes the channel 0)")
    try:
        _ = src.scale
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return src


def _integrity(message: str, entry: dict[str, Any]) -> Integrity:
    """An :class:`Integrity` from a signal map's entry; unknown keys give an error naming them."""
    known = {f.name for f in fields(Integrity)} - {"message"}
    if not isinstance(entry, dict):
        raise ValueError(f"integrity {message} = {show(entry)}: must be a mapping with {', '.join(sorted(known))}")
    unknown = sorted(set(entry) - known)
    if unknown:
        raise ValueError(f"integrity {message}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    kwargs, problems = check(Integrity, {"counter": None, "checksum": None, **entry}, f"integrity.{message}")
    if problems:
        raise ValueError("; ".join(problems))
    return Integrity(message, **kwargs)
