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

from pipeline.canbus.dbc import cycle_time_s
from pipeline.canbus.e2e import checksum_byte, protect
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
        x = values[sig.name]
        lo = sig.minimum if sig.minimum is not None else -np.inf
        hi = sig.maximum if sig.maximum is not None else np.inf
        out[sig.name] = float(min(max(x, lo), hi))
    return out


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
    names = [*OBS_CHANNELS, *ACTION_CHANNELS]
    by_message: dict[str, list] = {}
    for ch in names:
        src = smap.channels.get(ch)
        if src is not None:
            by_message.setdefault(src.message, []).append(src)
    message_names = sorted(by_message) + ([STATUS_MESSAGE] if STATUS_MESSAGE in {m.name for m in db.messages}
                                           else [])
    out: list[tuple[float, int, bytes]] = []
    for name in message_names:
        msg = db.get_message_by_name(name)
        period = cycle_time_s(msg, default_s=SAMPLE_PERIOD)
        times = np.arange(_phase(msg, period), duration, period)
        jitter = rng.uniform(0.0, JITTER_S, len(times))
        integ = smap.integrity.get(name)
        for n, t in enumerate(times):
            k = min(int(t / SAMPLE_PERIOD + 1e-9), n_frames - 1)
            kc = min(int(t / COMMAND_PERIOD + 1e-9), len(commands) - 1)
            values = _default_values(msg, n)
            for src in by_message.get(name, []):
                x = float(commands[kc, ACTION_CHANNELS.index(src.channel)]) if src.channel in ACTION_CHANNELS \
                    else float(frames[k, OBS_CHANNELS.index(src.channel)])
                y, sign = src.from_channel(x)
                values[src.signal] = y
                if src.sign_signal:
                    values[src.sign_signal] = sign
            _fill_status(name, values, frames[k], commands[kc], extras, k, n)
            if integ and integ.counter:
                values[integ.counter] = n % 16
            if integ and integ.checksum:
                values[integ.checksum] = 0
            data = bytearray(msg.encode(_clip(msg, values), strict=False, padding=True))
            if integ and integ.checksum:
                protect(msg, integ.checksum, data)
                if faults.bad_checksum and rng.random() < faults.bad_checksum:
                    data[checksum_byte(msg.get_signal_by_name(integ.checksum))] ^= 0x5A
            if faults.drop and rng.random() < faults.drop:
                continue
            out.append((t + jitter[n], msg.frame_id, bytes(data)))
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
                 extras: dict[str, np.ndarray], k: int, n: int) -> None:
    """Unmapped signals with physical meaning: qualifiers, brake light, master pressure, HCU status pages."""
    f_brake = obs[OBS_CHANNELS.index("f_brake")]
    fills = {
        "GndSpd_Valid": 1,
        "BrkLightSw": int(f_brake > 10.0),
        "MasterCylPress": float(extras["master_pressure"][k]) if "master_pressure" in extras else 0.0,
        "ValveCmd_Mode": int(np.any(cmd != 3)),
        "PumpMotorOn": int(np.any(cmd == 2)),
        "ValveTemp": 35.0,
        "SupplyVoltage": 13.8,
    }
    for key, val in fills.items():
        if key in values:
            values[key] = val
