"""End-to-end protection of safety messages: 4-bit rolling counter and CRC-8 SAE J1850 checksum.

The checksum covers every payload byte except the checksum byte itself, then the low byte of the frame ID (a
"data ID", as in AUTOSAR E2E profile 1), so a frame copied onto another ID fails. The checksum signal must be a
byte-aligned 8-bit field.
"""

from __future__ import annotations

import numpy as np
from cantools.database.can import Message, Signal


def _table() -> np.ndarray:
    poly = 0x1D
    out = np.zeros(256, dtype=np.uint8)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out[byte] = crc
    return out


CRC8_TABLE = _table()


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) of ``data``; ``crc8_j1850(b"123456789") == 0x4B``."""
    crc = 0xFF
    for b in data:
        crc = int(CRC8_TABLE[crc ^ b])
    return crc ^ 0xFF


def crc8_j1850_rows(data: np.ndarray) -> np.ndarray:
    """Row-wise CRC-8 SAE J1850 of a byte matrix ``(N, L)`` (vectorised over frames)."""
    crc = np.full(data.shape[0], 0xFF, dtype=np.uint8)
    for j in range(data.shape[1]):
        crc = CRC8_TABLE[crc ^ data[:, j]]
    return crc ^ np.uint8(0xFF)


def checksum_byte(signal: Signal) -> int:
    """Payload byte index of an 8-bit byte-aligned checksum signal."""
    if signal.length != 8 or (signal.byte_order == "little_endian" and signal.start % 8) or (
            signal.byte_order == "big_endian" and signal.start % 8 != 7):
        raise ValueError(f"checksum signal {signal.name} must be an 8-bit byte-aligned field")
    return signal.start // 8


def frame_checksum(message: Message, checksum_signal: str, data: bytes) -> int:
    """The checksum a frame of ``message`` should carry, given its payload (the checksum byte is ignored)."""
    idx = checksum_byte(message.get_signal_by_name(checksum_signal))
    covered = bytes(data[:idx]) + bytes(data[idx + 1:]) + bytes([message.frame_id & 0xFF])
    return crc8_j1850(covered)


def protect(message: Message, checksum_signal: str, data: bytearray) -> bytearray:
    """Write the checksum into an encoded payload in place; returns it."""
    data[checksum_byte(message.get_signal_by_name(checksum_signal))] = frame_checksum(message, checksum_signal,
                                                                                        data)
    return data
