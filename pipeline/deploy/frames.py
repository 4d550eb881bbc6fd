"""Live CAN frames, one at a time: receive and check (counter, checksum, length, plausibility) and decode into
contract channels; build the HCU valve-command frame. The per-log decoder (``canbus/decode.py``) does the same
checks in bulk on recorded logs; this is its online counterpart, on the same DBC and signal map, with the same
parts: frames keyed by ID and the extended-ID flag, the raw rolling counter (``e2e.Protection.counters``), the
checksum (``Protection.verify``) and the channel conversion (``ChannelSource.to_channel``). One difference: a
live counter may skip lost frames (``max_counter_step``), where the offline gate counts every skip as an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can
import numpy as np
from cantools.database.can import Database, Message

from pipeline.canbus.e2e import Protection
from pipeline.canbus.encode import MessagePlan
from pipeline.canbus.reader import frame_key
from pipeline.canbus.signalmap import ChannelSource, SignalMap
from pipeline.contract import ACTION_CHANNELS, PHYSICAL_RANGE

COMMAND_MESSAGE = "HCU_VALVE_CMD"
MODE_SIGNAL = "ValveCmd_Mode"
MODE_PASSIVE, MODE_ACTIVE, MODE_SAFE = 0, 1, 2  #: ValveCmd_Mode: no control / policy / safe mode
MAX_COUNTER_STEP = 3  #: a rolling counter may skip up to 2 lost frames; a repeat or a larger jump is a fault


def max_counter_step(modulo: int) -> int:
    """The largest step a rolling counter wrapping at ``modulo`` may take (lost frames): ``MAX_COUNTER_STEP``, but
    at most half the modulo, so that a step back (a repeated old frame) is never taken for skipped frames (a 2-bit
    counter: steps 1 and 2 only; 3 is a step back)."""
    return min(MAX_COUNTER_STEP, modulo // 2)


@dataclass
class _Source:
    message: Message
    channels: list[tuple[int, ChannelSource, float, float]]  #: (index in ``channels``, source, plausible lo, hi)
    protection: Protection | None
    extra: list[str] = field(default_factory=list)  #: raw signals kept by name
    last_counter: int | None = None  #: raw counter of the last frame that passed its length and checksum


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
        self._by_key: dict[int, _Source] = {}
        for i, ch in enumerate(channels):
            src = smap.channels[ch]
            msg = db.get_message_by_name(src.message)
            integ = smap.integrity.get(src.message)
            entry = self._by_key.setdefault(frame_key(msg.frame_id, msg.is_extended_frame),
                                            _Source(msg, [], Protection(msg, integ) if integ else None))
            entry.channels.append((i, src, *PHYSICAL_RANGE[ch]))
        for name in extra:
            for entry in self._by_key.values():
                if name in {s.name for s in entry.message.signals}:
                    entry.extra.append(name)

    def feed(self, frame: can.Message) -> bool:
        """Take one received frame; returns whether it was accepted (unknown frames are ignored: False)."""
        src = self._by_key.get(frame_key(frame.arbitration_id, frame.is_extended_id))
        if src is None:
            return False
        msg, data, prot = src.message, bytes(frame.data), src.protection
        if len(data) != msg.length:
            self.faults.append(f"{msg.name}: length {len(data)} != {msg.length}")
            return False
        row = np.frombuffer(data, dtype=np.uint8)[None, :]
        if prot and prot.integ.checksum and not prot.verify(row)[0]:
            self.faults.append(f"{msg.name}: checksum")
            return False
        if prot and prot.integ.counter:
            ctr = int(prot.counters(row)[0])
            last, src.last_counter = src.last_counter, ctr
            if last is not None and not 1 <= (ctr - last) % prot.modulo <= max_counter_step(prot.modulo):
                self.faults.append(f"{msg.name}: counter {last} -> {ctr}")
                return False
        decoded = msg.decode(data, decode_choices=False)
        for i, ch, lo, hi in src.channels:
            v = float(ch.to_channel(sum(decoded[s] for s in ch.signals),
                                    decoded[ch.sign_signal] if ch.sign_signal else None))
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
                           is_extended_id=self.plan.msg.is_extended_frame, is_rx=False)
