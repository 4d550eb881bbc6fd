"""Encode a simulated run into the CAN frames a test-track logger would record.

Each message of the DBC that carries a mapped channel (plus the HCU status page) is sent at its own period
(``GenMsgCycleTime``) with a fixed phase (frame ID modulo period, in ms) and a small bus jitter. A frame
carries the latest 10 ms sensor sample (or 20 ms valve command) at its send time; values are clipped into the
signal's range as an ECU saturates them; safety messages get their rolling counter and checksum. Optional bus
faults (dropped frames, corrupted checksums) exercise the decoder's quality gate.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np
from cantools.database.can import Database, Message

from pipeline.canbus.dbc import cycle_time_s, physical_range
from pipeline.canbus.e2e import Protection
from pipeline.canbus.signalmap import SignalMap
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS

SAMPLE_PERIOD = 0.01  #: sensor samples (s)
COMMAND_PERIOD = 0.02  #: valve commands (s)
JITTER_S = 0.0003  #: largest arbitration delay added to a frame (s)
STATUS_MESSAGE = "HCU_STATUS"


@dataclass(frozen=True)
class BusFaults:
    """Probabilities per frame of bus faults injected into a log (all off by default)."""

    drop: float = 0.0  #: frame lost
    bad_checksum: float = 0.0  #: checksum byte corrupted
    seed: int = 0

    @property
    def any(self) -> bool:
        return self.drop > 0 or self.bad_checksum > 0


def _phase(message: Message, period: float) -> float:
    return (message.frame_id % max(round(period * 1000), 1)) / 1000.0


def _clip(message: Message, values: dict[str, float]) -> dict[str, float]:
    """Values saturated into each signal's range; for a multiplexed message only the selected page's signals."""
    mux = {s.name: values.get(s.name, 0) for s in message.signals if s.is_multiplexer}
    out = {}
    for sig in message.signals:
        if sig.name not in values:
            continue
        if sig.multiplexer_ids is not None and not any(mux.get(sig.multiplexer_signal) == i
                                                       for i in sig.multiplexer_ids):
            continue
        lo, hi = physical_range(sig)
        out[sig.name] = float(min(max(values[sig.name], lo), hi))
    return out


class MessagePlan:
    """One DBC message as the car sends it: period, phase, the channels it carries, its counter and checksum.

    ``encode(n, frame, command)`` builds the payload of its ``n``-th transmission from the latest 10 ms sample
    ``frame (18,)`` (contract order) and valve codes ``command (4,)`` — used for whole logs (:func:`encode_run`)
    and for a live bus (the software-in-the-loop rig)."""

    def __init__(self, db: Database, smap: SignalMap, name: str) -> None:
        self.msg = db.get_message_by_name(name)
        self.name = name
        self.period = cycle_time_s(self.msg, default_s=SAMPLE_PERIOD)
        self.phase = _phase(self.msg, self.period)
        self.sources = [src for ch, src in smap.channels.items() if src.message == name
                        and ch in (*OBS_CHANNELS, *ACTION_CHANNELS)]
        self.steps = {src.channel: tuple(float(self.msg.get_signal_by_name(n).scale) for n in src.signals)
                      for src in self.sources}
        self.integrity = smap.integrity.get(name)
        self.protection = Protection(self.msg, self.integrity) if self.integrity else None

    def times(self, duration: float) -> np.ndarray:
        """Send times (s from the run's start) up to ``duration``."""
        return np.arange(self.phase, duration, self.period)

    def encode(self, n: int, frame: np.ndarray, command: np.ndarray, extras: dict[str, float] | None = None
               ) -> bytearray:
        """The protected payload of transmission ``n``; ``extras`` holds unmapped values (``master_pressure``
        MPa, ``valve_mode`` 0/1/2)."""
        values = _default_values(self.msg, n)
        for src in self.sources:
            x = float(command[ACTION_CHANNELS.index(src.channel)]) if src.channel in ACTION_CHANNELS \
                else float(frame[OBS_CHANNELS.index(src.channel)])
            y, sign = src.from_channel(x)
            values |= dict(zip(src.signals, src.split(y, self.steps[src.channel]), strict=True))
            if src.sign_signal:
                values[src.sign_signal] = sign
        _fill_status(self.name, values, frame, command, extras or {}, n)
        integ = self.integrity
        if integ and integ.counter:
            values[integ.counter] = n % self.protection.modulo
        if integ and integ.checksum:
            values[integ.checksum] = 0
        data = bytearray(self.msg.encode(_clip(self.msg, values), strict=False, padding=True))
        return self.protection.protect(data) if self.protection else data

    def corrupt(self, data: bytearray) -> bytearray:
        """``data`` with its checksum field flipped (a bus fault)."""
        return self.protection.corrupt(data)


def message_plans(db: Database, smap: SignalMap) -> list[MessagePlan]:
    """Every message that carries a mapped channel, plus the HCU status page when the DBC has one (sorted)."""
    names = sorted({src.message for ch, src in smap.channels.items() if ch in (*OBS_CHANNELS, *ACTION_CHANNELS)})
    names += [STATUS_MESSAGE] if STATUS_MESSAGE in {m.name for m in db.messages} else []
    return [MessagePlan(db, smap, n) for n in names]


def encode_run(db: Database, smap: SignalMap, frames: np.ndarray, commands: np.ndarray, n_frames: int,
               extras: dict[str, np.ndarray] | None = None, start_time: float = 0.0,
               faults: BusFaults | None = None) -> list[can.Message]:
    """CAN messages of one run, time-ordered.

    ``frames (T100, 18)`` are the measured 10 ms samples in contract order, ``commands (T50, 4)`` the valve codes;
    ``n_frames`` limits the run's length; ``extras`` holds optional per-sample series for unmapped signals
    (``master_pressure`` MPa). ``start_time`` (s, epoch) offsets every timestamp.
    """
    faults = faults or BusFaults()
    rng = np.random.default_rng(faults.seed)
    extras = extras or {}
    duration = n_frames * SAMPLE_PERIOD
    out: list[tuple[float, int, bytes]] = []
    for plan in message_plans(db, smap):
        times = plan.times(duration)
        jitter = rng.uniform(0.0, JITTER_S, len(times))
        for n, t in enumerate(times):
            k = min(int(t / SAMPLE_PERIOD + 1e-9), n_frames - 1)
            kc = min(int(t / COMMAND_PERIOD + 1e-9), len(commands) - 1)
            data = plan.encode(n, frames[k], commands[kc], {key: float(x[k]) for key, x in extras.items()})
            if plan.integrity and plan.integrity.checksum and faults.bad_checksum \
                    and rng.random() < faults.bad_checksum:
                plan.corrupt(data)
            if faults.drop and rng.random() < faults.drop:
                continue
            out.append((t + jitter[n], plan.msg.frame_id, bytes(data)))
    out.sort(key=lambda r: r[0])
    return [can.Message(timestamp=float(start_time + t), arbitration_id=fid, is_extended_id=False, data=d, channel=0)
            for t, fid, d in out]


def _default_values(msg: Message, n: int) -> dict[str, float]:
    values: dict[str, float] = {}
    for sig in msg.signals:
        if sig.is_multiplexer:
            values[sig.name] = n % 2
        elif sig.minimum is not None and sig.minimum > 0:
            values[sig.name] = sig.minimum
        else:
            values[sig.name] = 0
    return values


def _fill_status(name: str, values: dict[str, float], obs: np.ndarray, cmd: np.ndarray,
                 extras: dict[str, float], n: int) -> None:
    """Unmapped signals with physical meaning: qualifiers, brake light, master pressure, HCU status pages."""
    f_brake = obs[OBS_CHANNELS.index("f_brake")]
    fills = {
        "GndSpd_Valid": 1,
        "BrkLightSw": int(f_brake > 10.0),
        "MasterCylPress": float(extras.get("master_pressure", 0.0)),
        "ValveCmd_Mode": int(extras.get("valve_mode", np.any(cmd != 3))),  # 0 passive, 1 active, 2 safe mode
        "PumpMotorOn": int(np.any(cmd == 2)),
        "ValveTemp": 35.0,
        "SupplyVoltage": 13.8,
    }
    for key, val in fills.items():
        if key in values:
            values[key] = val
