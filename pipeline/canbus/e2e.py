"""End-to-end protection of safety messages: a rolling counter and a checksum, in one of several schemes.

A signal map's ``integrity`` entry names, per message, its counter and checksum signals and the algorithm
(:data:`ALGORITHMS`); what the checksum field carries:

- ``crc8_j1850`` (default; our test car): CRC-8 SAE J1850 over the payload without the checksum byte, then a
  data ID byte (``data_id``; default the frame ID's low byte, AUTOSAR E2E profile 1 style).
- ``crc8_autosar`` (VW MQB; AUTOSAR E2E profile 2): CRC-8/AUTOSAR (poly 0x2F) over the same bytes; ``data_id``
  is required: one byte, or 16 indexed by the counter value.
- ``sum8``: (sum of the payload bytes with the checksum bits zeroed [+ the payload length if ``add_length``]
  [+ the frame ID's bytes if ``add_id``]) mod 2 ** field length; ``toyota_sum8`` is ``sum8`` with both.
- ``honda_nibble`` (Honda): (8 - the nibble sum of the frame ID and of the payload with the checksum bits zeroed,
  + 3 for an extended ID) mod 16.
- ``xor8`` (VW PQ): XOR of the payload bytes without the checksum byte.

The CRCs and ``xor8`` need a byte-aligned 8-bit checksum field; the sums take any field. Checks compare with
the checksum field's decoded raw value, so 4-bit and non-aligned fields work. A counter must step by 1 modulo
``2 ** (counter signal's length)`` (``counter_modulo`` overrides). Everything is vectorised over frames; the
arithmetic lives in :mod:`pipeline.canbus.checksums`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from cantools.database.can import Message, Signal

from pipeline.canbus import checksums as cs

DATA_ID_TABLE = 16  #: a data-ID list has one entry per counter value (AUTOSAR E2E profile 2)


@dataclass(frozen=True)
class Integrity:
    """Counter and checksum signals of one safety message, and the scheme that protects it."""

    message: str
    counter: str | None
    checksum: str | None
    algorithm: str = "crc8_j1850"
    data_id: int | tuple[int, ...] | None = None  #: CRC data ID: one byte, or 16 indexed by the counter
    add_length: bool | None = None  #: sum8: add the payload length (bytes); None = the algorithm's default
    add_id: bool | None = None  #: sum8: add the frame ID's bytes; None = the algorithm's default
    counter_modulo: int | None = None  #: counter wraps here; None = 2 ** (counter signal's length)


@dataclass(frozen=True)
class _Frames:
    """What an algorithm sees: payloads ``(N, L)`` with the checksum bits zeroed, and without the checksum byte
    (whole-byte fields only), the frame, the counter values and the scheme's options."""

    zeroed: np.ndarray
    without: np.ndarray | None
    message: Message
    counter: np.ndarray | None
    integ: Integrity
    options: dict[str, bool]


@dataclass(frozen=True)
class Algorithm:
    """One checksum algorithm of the registry."""

    expected: Callable[[_Frames], np.ndarray]
    whole_byte: bool = False  #: needs a byte-aligned 8-bit checksum field
    data_id: str = "none"  #: "none", "optional" or "required"
    options: dict[str, bool] = field(default_factory=dict)  #: option defaults


def _data_id_column(f: _Frames) -> np.ndarray:
    did = f.integ.data_id
    n = len(f.zeroed)
    if did is None:
        return np.full(n, f.message.frame_id & 0xFF, dtype=np.uint8)
    if isinstance(did, int):
        return np.full(n, did, dtype=np.uint8)
    return np.asarray(did, dtype=np.uint8)[f.counter.astype(np.int64) % len(did)]


def _crc(poly: int) -> Callable[[_Frames], np.ndarray]:
    def expected(f: _Frames) -> np.ndarray:
        return cs.crc8_rows(np.concatenate([f.without, _data_id_column(f)[:, None]], axis=1), poly)
    return expected


def _sum8(f: _Frames) -> np.ndarray:
    s = cs.sum_rows(f.zeroed)
    s += f.zeroed.shape[1] if f.options["add_length"] else 0
    return s + (cs.int_digit_sum(f.message.frame_id, 8) if f.options["add_id"] else 0)


def _honda_nibble(f: _Frames) -> np.ndarray:
    s = cs.nibble_sum_rows(f.zeroed) + cs.int_digit_sum(f.message.frame_id, 4)
    return 8 - s + (3 if f.message.is_extended_frame else 0)


ALGORITHMS: dict[str, Algorithm] = {
    "crc8_j1850": Algorithm(_crc(cs.J1850_POLY), whole_byte=True, data_id="optional"),
    "crc8_autosar": Algorithm(_crc(cs.AUTOSAR_POLY), whole_byte=True, data_id="required"),
    "sum8": Algorithm(_sum8, options={"add_length": False, "add_id": False}),
    "toyota_sum8": Algorithm(_sum8, options={"add_length": True, "add_id": True}),
    "honda_nibble": Algorithm(_honda_nibble),
    "xor8": Algorithm(lambda f: cs.xor_rows(f.without), whole_byte=True),
}


def field_bits(signal: Signal) -> list[tuple[int, int]]:
    """``(byte, bit)`` of each bit of a signal, least significant first (Intel or Motorola numbering)."""
    if signal.byte_order == "little_endian":
        return [((signal.start + k) // 8, (signal.start + k) % 8) for k in range(signal.length)]
    out, pos = [], signal.start  # Motorola: start is the MSB; walk down a byte, then on to the next byte's MSB
    for _ in range(signal.length):
        out.append((pos // 8, pos % 8))
        pos = pos - 1 if pos % 8 else pos + 15
    return out[::-1]


def _segments(bits: list[tuple[int, int]]) -> list[tuple[int, int, int, int]]:
    """A field's bits (least significant first) as runs inside one byte: (byte, lowest bit, mask, value shift)."""
    out: list[tuple[int, int, int, int]] = []
    for k, (byte, bit) in enumerate(bits):
        if out and out[-1][0] == byte and bit == out[-1][1] + out[-1][2].bit_length():
            b, lo, mask, shift = out[-1]
            out[-1] = (b, lo, (mask << 1) | 1, shift)
        else:
            out.append((byte, bit, 1, k))
    return out


def checksum_byte(signal: Signal) -> int:
    """Payload byte index of an 8-bit byte-aligned checksum signal."""
    bits = field_bits(signal)
    if signal.length != 8 or len({b for b, _ in bits}) != 1:
        raise ValueError(f"checksum signal {signal.name} must be an 8-bit byte-aligned field (it has "
                         f"{signal.length} bits from bit {signal.start})")
    return bits[0][0]


def counter_modulo(integ: Integrity, message: Message) -> int:
    """Where the rolling counter wraps: the map's ``counter_modulo``, else 2 ** its signal's length."""
    return integ.counter_modulo or 2 ** message.get_signal_by_name(integ.counter).length


def counter_jumps(counter: np.ndarray, modulo: int) -> np.ndarray:
    """Frames whose counter does not follow the previous frame's by exactly 1 (mod ``modulo``); the first is
    never a jump."""
    bad = np.zeros(len(counter), dtype=bool)
    bad[1:] = (np.diff(counter.astype(np.int64)) % modulo) != 1
    return bad


def integrity_problems(integ: Integrity, message: Message) -> list[str]:
    """Everything wrong with ``integ`` for ``message``, one line each (empty when it fits)."""
    where = f"integrity {integ.message}"
    names = {s.name for s in message.signals}
    out = [f"{where}: signal {s!r} not in the message" for s in (integ.counter, integ.checksum) if s and s not in names]
    algo = ALGORITHMS.get(integ.algorithm)
    if algo is None:
        return out + [f"{where}: unknown algorithm {integ.algorithm!r}; known: {', '.join(ALGORITHMS)}"]
    if out:
        return out
    if algo.whole_byte and integ.checksum:
        try:
            checksum_byte(message.get_signal_by_name(integ.checksum))
        except ValueError as exc:
            out.append(f"{where}: {integ.algorithm} needs an 8-bit byte-aligned checksum field; {exc}")
    did = integ.data_id
    if algo.data_id == "required" and did is None:
        out.append(f"{where}: {integ.algorithm} needs data_id (one byte, or {DATA_ID_TABLE} indexed by the counter)")
    elif algo.data_id == "none" and did is not None:
        out.append(f"{where}: {integ.algorithm} takes no data_id")
    elif isinstance(did, tuple) and (len(did) != DATA_ID_TABLE or not integ.counter):
        out.append(f"{where}: a data_id list needs {DATA_ID_TABLE} values and a counter (got {len(did)} values, "
                   f"counter {integ.counter!r})")
    if did is not None and not all(0 <= d <= 0xFF for d in (did if isinstance(did, tuple) else (did,))):
        out.append(f"{where}: data_id values must be bytes (0..255)")
    unused = [k for k in ("add_length", "add_id") if getattr(integ, k) is not None and k not in algo.options]
    out += [f"{where}: {integ.algorithm} takes no {k}" for k in unused]
    if integ.counter_modulo is not None and integ.counter and not \
            2 <= integ.counter_modulo <= 2 ** message.get_signal_by_name(integ.counter).length:
        out.append(f"{where}: counter_modulo {integ.counter_modulo} does not fit the "
                   f"{message.get_signal_by_name(integ.counter).length}-bit counter")
    return out


class Protection:
    """The scheme of one message, ready to check frames in bulk and to protect encoded payloads."""

    def __init__(self, message: Message, integ: Integrity) -> None:
        problems = integrity_problems(integ, message)
        if problems:
            raise ValueError(problems[0])
        self.message, self.integ = message, integ
        self.algo = ALGORITHMS[integ.algorithm]
        self.options = {k: v if getattr(integ, k) is None else bool(getattr(integ, k))
                        for k, v in self.algo.options.items()}
        self.sum_bits = field_bits(message.get_signal_by_name(integ.checksum)) if integ.checksum else []
        self.ctr_bits = field_bits(message.get_signal_by_name(integ.counter)) if integ.counter else []
        self.modulo = counter_modulo(integ, message) if integ.counter else 0
        self.mask = np.full(message.length, 0xFF, dtype=np.uint8)
        for byte, bit in self.sum_bits:
            self.mask[byte] &= ~np.uint8(1 << bit)
        self.field_mask = (1 << len(self.sum_bits)) - 1
        cut = self.sum_bits[0][0] if self.algo.whole_byte and self.sum_bits else -1
        self.keep = [j for j in range(message.length) if j != cut]  #: payload bytes a whole-byte scheme covers
        self._sum_segments, self._ctr_segments = _segments(self.sum_bits), _segments(self.ctr_bits)

    @staticmethod
    def _read(data: np.ndarray, segments: list[tuple[int, int, int, int]]) -> np.ndarray:
        out = np.zeros(len(data), dtype=np.int64)
        for byte, bit, mask, k in segments:
            out |= ((data[:, byte].astype(np.int64) >> bit) & mask) << k
        return out

    def counters(self, data: np.ndarray) -> np.ndarray | None:
        """Raw counter values ``(N,)`` of payloads ``(N, L)`` (None without a counter)."""
        return self._read(data, self._ctr_segments) if self.ctr_bits else None

    def expected(self, data: np.ndarray) -> np.ndarray:
        """The checksum each payload of ``(N, L)`` should carry, ``int64 (N,)``."""
        without = data[:, self.keep] if self.algo.whole_byte else None
        ctr = self.counters(data) if isinstance(self.integ.data_id, tuple) else None  # a data ID per counter value
        f = _Frames(data & self.mask, without, self.message, ctr, self.integ, self.options)
        return self.algo.expected(f).astype(np.int64) & self.field_mask

    def verify(self, data: np.ndarray) -> np.ndarray:
        """Which payloads of ``(N, L)`` carry the right checksum (all, without a checksum)."""
        if not self.sum_bits:
            return np.ones(len(data), dtype=bool)
        return self.expected(data) == self._read(data, self._sum_segments)

    def _write(self, data: bytearray, value: int) -> bytearray:
        for k, (byte, bit) in enumerate(self.sum_bits):
            data[byte] = (data[byte] & ~(1 << bit)) | (((value >> k) & 1) << bit)
        return data

    def protect(self, data: bytearray) -> bytearray:
        """Write the checksum into an encoded payload (its counter already set) in place; returns it."""
        row = np.frombuffer(bytes(data), dtype=np.uint8)[None, :]
        return self._write(data, int(self.expected(row)[0])) if self.sum_bits else data

    def corrupt(self, data: bytearray) -> bytearray:
        """``data`` with its checksum field flipped (a bus fault; 0x5A on a checksum byte)."""
        row = np.frombuffer(bytes(data), dtype=np.uint8)[None, :]
        return self._write(data, int(self._read(row, self._sum_segments)[0]) ^ ((0x5A & self.field_mask) or 1))

    def frame_ok(self, data: bytes) -> bool:
        """Whether one payload carries the right checksum."""
        return bool(self.verify(np.frombuffer(data, dtype=np.uint8)[None, :])[0])
