"""Live CAN frames, one at a time: receive and check (counter, checksum, length, plausibility) and decode into
contract channels; build the HCU valve-command frame. The per-log decoder (``canbus/decode.py``) does the same
checks in bulk on recorded logs; this is its online counterpart, on the same DBC and signal map.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can
import numpy as np
from cantools.database.can import Database

from pipeline.canbus.e2e import Protection
from pipeline.canbus.encode import MessagePlan
from pipeline.canbus.signalmap import SignalMap
from pipeline.contract import ACTION_CHANNELS, PHYSICAL_RANGE

COMMAND_MESSAGE = "HCU_VALVE_CMD"
MODE_SIGNAL = "ValveCmd_Mode"
MODE_PASSIVE, MODE_ACTIVE, MODE_FALLBACK = 0, 1, 2  #: ValveCmd_Mode: no control / policy / safe mode
MAX_COUNTER_STEP = 3  #: a rolling counter may skip up to 2 lost frames; a repeat or a larger jump is a fault


@dataclass
class _Source:
    message: object
    channels: list[tuple]  #: (index, signals summed, scale, offset, sign signal, sign value meaning negative, lo, hi)
    protection: Protection | None
    extra: list[str] = field(default_factory=list)  #: raw signals kept by name


class LiveDecoder:
    """Latest value and arrival time of each of ``channels`` (contract units), from frames fed one by one.

    A frame failing its checksum, rolling counter or length is rejected (its values are not taken) and named in
    ``faults``; a decoded value outside the contract's plausible range is taken as NaN. ``extra`` names raw
    signals to keep as well (e.g. the command frame's mode)."""

    def __init__(self, db: Database, smap: SignalMap, channels: tuple[str, ...], extra: tuple[str, ...] = ()) -> None:
        self.channels = channels
        self.values = np.full(len(channels), np.nan)
        self.times = np.full(len(channels), -np.inf)
        self.extra: dict[str, float] = {}
        self.faults: list[str] = []
        self._last_counter: dict[int, int] = {}
        self._by_id: dict[int, _Source] = {}
        for i, ch in enumerate(channels):
            src = smap.channels[ch]
            msg = db.get_message_by_name(src.message)
            integ = smap.integrity.get(src.message)
            entry = self._by_id.setdefault(msg.frame_id, _Source(msg, [], Protection(msg, integ) if integ else None))
            lo, hi = PHYSICAL_RANGE[ch]
            entry.channels.append((i, src.signals, src.scale, src.offset, src.sign_signal, src.sign_negative_when,
                                   lo, hi))
        for name in extra:
            for entry in self._by_id.values():
                if name in {s.name for s in entry.message.signals}:
                    entry.extra.append(name)

    def feed(self, frame: can.Message) -> bool:
        """Take one received frame; returns whether it was accepted (unknown frames are ignored: False)."""
        src = self._by_id.get(frame.arbitration_id)
        if src is None:
            return False
        msg, data, fid = src.message, bytes(frame.data), frame.arbitration_id
        if len(data) != msg.length:
            self.faults.append(f"{msg.name}: length {len(data)} != {msg.length}")
            return False
        prot = src.protection
        if prot and prot.integ.checksum and not prot.frame_ok(data):
            self.faults.append(f"{msg.name}: checksum")
            return False
        decoded = msg.decode(data, decode_choices=False)
        if prot and prot.integ.counter:
            ctr = int(decoded[prot.integ.counter])
            last = self._last_counter.get(fid)
            self._last_counter[fid] = ctr
            if last is not None and not 1 <= (ctr - last) % prot.modulo <= MAX_COUNTER_STEP:
                self.faults.append(f"{msg.name}: counter {last} -> {ctr}")
                return False
        for i, signals, scale, offset, sign_signal, negative_when, lo, hi in src.channels:  # ChannelSource.to_channel
            v = sum(decoded[s] for s in signals) * scale
            if sign_signal and decoded[sign_signal] == negative_when:
                v = -v
            v += offset
            self.values[i] = v if lo <= v <= hi else np.nan
            self.times[i] = frame.timestamp
        for name in src.extra:
            self.extra[name] = float(decoded[name])
        return True

    def take_faults(self) -> list[str]:
        """The faults seen since the last call."""
        out, self.faults = self.faults, []
        return out


class CommandEncoder:
    """The HCU valve-command frame: four codes, the mode, rolling counter and checksum."""

    def __init__(self, db: Database, smap: SignalMap) -> None:
        self.plan = MessagePlan(db, smap, COMMAND_MESSAGE)
        if {src.channel for src in self.plan.sources} != set(ACTION_CHANNELS):
            raise ValueError(f"the signal map must map {', '.join(ACTION_CHANNELS)} onto {COMMAND_MESSAGE}")
        self.n = 0

    def frame(self, codes: np.ndarray, mode: int, timestamp: float) -> can.Message:
        data = self.plan.encode(self.n, np.zeros(18), np.asarray(codes), {"valve_mode": mode})
        self.n += 1
        return can.Message(timestamp=timestamp, arbitration_id=self.plan.msg.frame_id, data=bytes(data),
                           is_extended_id=False, is_rx=False)
