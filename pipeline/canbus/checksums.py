"""Checksum arithmetic of CAN payloads, vectorised over frames: CRC-8 with any polynomial, byte sums, XOR,
nibble sums.

Every row function takes a byte matrix ``(N, L)`` (one frame per row, ``uint8``) and returns one value per
frame; which bytes are covered, and what is added (frame ID, length, data ID), is the integrity scheme's
business (:mod:`pipeline.canbus.e2e`).
"""

from __future__ import annotations

import numpy as np

J1850_POLY = 0x1D  #: CRC-8 SAE J1850 (init 0xFF, xor-out 0xFF); check value 0x4B
AUTOSAR_POLY = 0x2F  #: CRC-8/AUTOSAR, the 8H2F of AUTOSAR E2E profile 2 (init 0xFF, xor-out 0xFF); check 0xDF


def crc8_table(poly: int) -> np.ndarray:
    """The 256-entry lookup table of an MSB-first CRC-8 with polynomial ``poly``."""
    out = np.zeros(256, dtype=np.uint8)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out[byte] = crc
    return out


_TABLES = {poly: crc8_table(poly) for poly in (J1850_POLY, AUTOSAR_POLY)}


def _table(poly: int) -> np.ndarray:
    if poly not in _TABLES:
        _TABLES[poly] = crc8_table(poly)
    return _TABLES[poly]


def crc8_rows(data: np.ndarray, poly: int, init: int = 0xFF, xor_out: int = 0xFF) -> np.ndarray:
    """Row-wise CRC-8 of a byte matrix ``(N, L)`` -> ``uint8 (N,)``."""
    if data.shape[0] == 1:  # one frame (an encoder, a live bus): plain integers are faster than array steps
        return np.array([crc8(data[0].tobytes(), poly, init, xor_out)], dtype=np.uint8)
    table = _table(poly)
    crc = np.full(data.shape[0], init, dtype=np.uint8)
    for j in range(data.shape[1]):
        crc = table[crc ^ data[:, j]]
    return crc ^ np.uint8(xor_out)


def crc8(data: bytes, poly: int, init: int = 0xFF, xor_out: int = 0xFF) -> int:
    """CRC-8 of one byte string (the scalar form of :func:`crc8_rows`)."""
    table = _table(poly)
    crc = init
    for b in data:
        crc = int(table[crc ^ b])
    return crc ^ xor_out


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 of ``data``; ``crc8_j1850(b"123456789") == 0x4B``."""
    return crc8(data, J1850_POLY)


def crc8_autosar(data: bytes) -> int:
    """CRC-8/AUTOSAR (poly 0x2F) of ``data``; ``crc8_autosar(b"123456789") == 0xDF``."""
    return crc8(data, AUTOSAR_POLY)


def sum_rows(data: np.ndarray) -> np.ndarray:
    """Sum of each row's bytes -> ``int64 (N,)``."""
    return data.astype(np.int64).sum(axis=1)


def xor_rows(data: np.ndarray) -> np.ndarray:
    """XOR of each row's bytes -> ``int64 (N,)``."""
    return np.bitwise_xor.reduce(data, axis=1).astype(np.int64) if data.shape[1] else np.zeros(len(data), np.int64)


def nibble_sum_rows(data: np.ndarray) -> np.ndarray:
    """Sum of each row's 4-bit nibbles -> ``int64 (N,)``."""
    d = data.astype(np.int64)
    return ((d & 0xF) + (d >> 4)).sum(axis=1)


def int_digit_sum(value: int, bits: int) -> int:
    """Sum of ``value``'s ``bits``-wide digits (bytes: 8, nibbles: 4), e.g. the bytes of a frame ID."""
    s, mask = 0, (1 << bits) - 1
    while value:
        s += value & mask
        value >>= bits
    return s
