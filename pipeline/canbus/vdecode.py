"""Vectorised signal decoding: all frames of one message at once, with array operations.

Frames of one arbitration ID form a byte matrix ``(N, L)``. Payloads of up to 8 bytes become one 64-bit word
per frame, read both little- and big-endian, so each signal is one shift and one mask; longer (CAN FD)
payloads assemble each signal from the bytes it spans. Two's complement, IEEE floats, scale and offset follow
the DBC; value tables stay integers (``decode_choices=False`` in cantools' terms); multiplexed signals are NaN
where their multiplexer selects another page. ``cantools`` is the oracle (``tests/canbus/test_vdecode.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cantools.database.can import Message, Signal


@dataclass(frozen=True)
class _Field:
    name: str
    byte_lo: int
    n_bytes: int
    shift: int  # of the LSB inside the assembled word
    mask: int
    big_endian: bool
    signed: bool
    float_bits: int  # 0, 32 or 64
    scale: float
    offset: float
    mux_signal: str | None
    mux_ids: tuple[int, ...]
    shift64: int  # shift inside the frame's 64-bit word (payloads <= 8 bytes)


def _field(sig: Signal) -> _Field:
    n = sig.length
    if sig.byte_order == "little_endian":
        lsb, msb = sig.start, sig.start + n - 1
        b_lo, b_hi = lsb // 8, msb // 8
        shift, shift64 = lsb - 8 * b_lo, lsb
    else:
        msb_lin = 8 * (sig.start // 8) + 7 - sig.start % 8
        lsb_lin = msb_lin + n - 1
        b_lo, b_hi = msb_lin // 8, lsb_lin // 8
        nb = b_hi - b_lo + 1
        shift, shift64 = 8 * nb - 1 - (lsb_lin - 8 * b_lo), 63 - lsb_lin
    return _Field(sig.name, b_lo, b_hi - b_lo + 1, shift, (1 << n) - 1, sig.byte_order == "big_endian",
                  bool(sig.is_signed), n if sig.is_float else 0, float(sig.scale), float(sig.offset),
                  sig.multiplexer_signal, tuple(sig.multiplexer_ids or ()), shift64)


class MessageDecoder:
    """Decodes every signal of one DBC message from a byte matrix of its frames."""

    def __init__(self, message: Message, signals: list[str] | None = None) -> None:
        self.message = message
        wanted = set(signals) if signals is not None else None
        fields = {s.name: _field(s) for s in message.signals}
        # multiplexers that wanted signals depend on must be decoded too
        keep = set(fields) if wanted is None else set(wanted)
        stack = list(keep)
        while stack:
            f = fields.get(stack.pop())
            if f and f.mux_signal and f.mux_signal not in keep:
                keep.add(f.mux_signal)
                stack.append(f.mux_signal)
        order = [s.name for s in message.signals if s.name in keep and s.is_multiplexer]
        order += [s.name for s in message.signals if s.name in keep and not s.is_multiplexer]
        self.fields = [fields[n] for n in order]

    def raw(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Raw unsigned field values ``uint64 (N,)`` per signal."""
        n, width = data.shape
        out = {}
        if width <= 8:
            padded = np.zeros((n, 8), dtype=np.uint8)
            padded[:, :width] = data
            le = padded.view("<u8")[:, 0]
            be = padded.view(">u8")[:, 0].astype(np.uint64)
            for f in self.fields:
                word = be if f.big_endian else le
                out[f.name] = (word >> np.uint64(f.shift64)) & np.uint64(f.mask)
            return out
        for f in self.fields:
            if f.n_bytes > 8:
                out[f.name] = np.array([_slow_raw(row, f) for row in data], dtype=np.uint64)
                continue
            word = np.zeros(n, dtype=np.uint64)
            for j in range(f.n_bytes):
                pos = 8 * (f.n_bytes - 1 - j) if f.big_endian else 8 * j
                word |= data[:, f.byte_lo + j].astype(np.uint64) << np.uint64(pos)
            out[f.name] = (word >> np.uint64(f.shift)) & np.uint64(f.mask)
        return out

    def decode(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Physical values ``float64 (N,)`` per signal; NaN where a multiplexer selects another page."""
        raws = self.raw(np.ascontiguousarray(data, dtype=np.uint8))
        out: dict[str, np.ndarray] = {}
        valid: dict[str, np.ndarray] = {}
        for f in self.fields:
            r = raws[f.name]
            if f.float_bits == 32:
                val = r.astype(np.uint32).view(np.float32).astype(np.float64)
            elif f.float_bits == 64:
                val = r.view(np.float64).copy()
            elif f.signed:
                bits = f.mask.bit_length()
                val = np.where(r >> np.uint64(bits - 1), r.astype(np.float64) - float(1 << bits), r.astype(np.float64))
            else:
                val = r.astype(np.float64)
            val = val * f.scale + f.offset
            ok = np.ones(len(r), dtype=bool)
            if f.mux_signal is not None:
                ok = valid[f.mux_signal] & np.isin(raws[f.mux_signal], np.array(f.mux_ids, dtype=np.uint64))
                val = np.where(ok, val, np.nan)
            valid[f.name] = ok
            out[f.name] = val
        return out


def _slow_raw(row: np.ndarray, f: _Field) -> int:
    chunk = bytes(row[f.byte_lo: f.byte_lo + f.n_bytes])
    word = int.from_bytes(chunk, "big" if f.big_endian else "little")
    return (word >> f.shift) & f.mask
