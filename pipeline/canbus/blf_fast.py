"""A fast BLF reader: python-can's container walk, then one compiled pass over the objects.

python-can's ``BLFReader`` builds one Python ``Message`` per frame, which dominates decoding time on long logs.
Here the (small number of) log containers are read and inflated in Python exactly as python-can does, and the
objects inside are parsed by a ``numba`` loop straight into arrays. Same results as python-can's reader for the
object types it yields (CAN_MESSAGE, CAN_MESSAGE2, CAN_FD_MESSAGE; error frames counted; unknown types skipped);
a CAN_FD_MESSAGE_64 object sends the file back to python-can. ``tests/canbus/test_blf_fast.py`` holds it equal.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
from can.io.blf import (
    FILE_HEADER_STRUCT,
    LOG_CONTAINER,
    LOG_CONTAINER_STRUCT,
    NO_COMPRESSION,
    OBJ_HEADER_BASE_STRUCT,
    ZLIB_DEFLATE,
    systemtime_to_timestamp,
)
from numba import njit

from pipeline.canbus.blf_check import blf_header

EXT_FLAG = np.uint32(1 << 31)
UNSUPPORTED = -2
PARSE_ERROR = -1


@njit(cache=True)
def _u16(b, p):
    return np.uint32(b[p]) | (np.uint32(b[p + 1]) << np.uint32(8))


@njit(cache=True)
def _u32(b, p):
    return _u16(b, p) | (_u16(b, p + 2) << np.uint32(16))


@njit(cache=True)
def _u64(b, p):
    return np.uint64(_u32(b, p)) | (np.uint64(_u32(b, p + 4)) << np.uint64(32))


@njit(cache=True)
def _scan(buf, write, ts, unit, key, length, data, is_fd, counts):
    """Walk the objects of the inflated container stream. With ``write`` False only count (``counts``: frames,
    error frames, remote frames, widest payload); returns the stop status (0 ok, -1 parse error, -2 unsupported)."""
    pos, n, max_pos = 0, 0, buf.shape[0]
    while True:
        found = -1
        for q in range(pos, min(pos + 8, max_pos - 3)):
            if buf[q] == 76 and buf[q + 1] == 79 and buf[q + 2] == 66 and buf[q + 3] == 74:  # b"LOBJ"
                found = q
                break
        if found < 0:
            counts[0] = n
            return 0 if pos + 8 > max_pos else PARSE_ERROR
        pos = found
        if pos + 16 > max_pos:
            break
        version = _u16(buf, pos + 6)
        obj_size = _u32(buf, pos + 8)
        obj_type = _u32(buf, pos + 12)
        next_pos = pos + obj_size
        if next_pos > max_pos:
            break
        p = pos + 16
        if version == 1:
            flags = _u32(buf, p)
            stamp = _u64(buf, p + 8)
            p += 16
        elif version == 2:
            flags = _u32(buf, p)
            stamp = _u64(buf, p + 8)
            p += 24
        else:
            pos = next_pos
            continue
        if obj_type == 1 or obj_type == 86 or obj_type == 100:
            fd = obj_type == 100
            mflags = buf[p + 2]
            can_id = _u32(buf, p + 4)
            if fd:
                nbytes = min(buf[p + 14], 64)
                dpos = p + 20
                fd_frame = (buf[p + 13] & 1) == 1
            else:
                nbytes = min(buf[p + 3], 8)  # python-can slices the 8-byte field by the DLC
                dpos = p + 8
                fd_frame = False
            if mflags & 0x80:
                counts[2] += 1
            else:
                if write:
                    ts[n] = stamp
                    unit[n] = flags
                    k = can_id & np.uint32(0x1FFFFFFF)
                    if can_id & np.uint32(0x80000000):
                        k = k | EXT_FLAG
                    key[n] = k
                    length[n] = nbytes
                    is_fd[n] = fd_frame
                    for j in range(nbytes):
                        data[n, j] = buf[dpos + j]
                elif nbytes > counts[3]:
                    counts[3] = nbytes
                n += 1
        elif obj_type == 73:
            counts[1] += 1
        elif obj_type == 101:
            return UNSUPPORTED
        pos = next_pos
    counts[0] = n
    return 0


def inflate(path: Path) -> tuple[np.ndarray, float, str | None]:
    """The concatenated inflated container data, the file's start timestamp, and why the walk stopped early
    (where python-can's reader would raise), if it did; ``ValueError`` for a file that is not a BLF log."""
    chunks: list[bytes] = []
    error = None
    with open(path, "rb") as f:
        header = blf_header(f.read(FILE_HEADER_STRUCT.size))  # ValueError: not a BLF log, or a cut header
        start = systemtime_to_timestamp(header[14:22])
        f.read(header[1] - FILE_HEADER_STRUCT.size)
        while True:
            at = f.tell()
            raw = f.read(OBJ_HEADER_BASE_STRUCT.size)
            if not raw:
                break
            if len(raw) < OBJ_HEADER_BASE_STRUCT.size:
                error = f"truncated: the object header at byte {at} is cut"
                break
            signature, _, _, obj_size, obj_type = OBJ_HEADER_BASE_STRUCT.unpack(raw)
            if signature != b"LOBJ" or obj_size < OBJ_HEADER_BASE_STRUCT.size:
                error = f"corrupt BLF: no object at byte {at}"
                break
            obj = f.read(obj_size - OBJ_HEADER_BASE_STRUCT.size)
            f.read(obj_size % 4)
            if obj_type != LOG_CONTAINER:
                continue
            if len(obj) < LOG_CONTAINER_STRUCT.size:
                error = f"truncated: the container at byte {at} is cut inside its header"
                break
            method, _ = LOG_CONTAINER_STRUCT.unpack_from(obj)
            body = obj[LOG_CONTAINER_STRUCT.size:]
            if method == NO_COMPRESSION:
                chunks.append(body)
            elif method == ZLIB_DEFLATE:
                try:
                    chunks.append(zlib.decompressobj().decompress(body))
                except zlib.error:
                    error = f"corrupt BLF: the container at byte {at} does not inflate"
                    break
    return np.frombuffer(b"".join(chunks), dtype=np.uint8), start, error


def read_blf_arrays(path: str | Path):
    """Frame arrays of a BLF file, or None when it holds objects only python-can's reader handles.

    Returns ``(t, key, length, data, is_fd, n_error, n_remote, error)``.
    """
    buf, start, error = inflate(Path(path))
    counts = np.zeros(4, dtype=np.int64)
    empty = np.zeros(0, dtype=np.uint64)
    status = _scan(buf, False, empty, empty.astype(np.uint32), empty.astype(np.uint32), empty.astype(np.uint8),
                   np.zeros((0, 8), dtype=np.uint8), empty.astype(np.bool_), counts)
    if status == UNSUPPORTED:
        return None
    n, width = int(counts[0]), max(int(counts[3]), 8)
    ts = np.zeros(n, dtype=np.uint64)
    unit = np.zeros(n, dtype=np.uint32)
    key = np.zeros(n, dtype=np.uint32)
    length = np.zeros(n, dtype=np.uint8)
    data = np.zeros((n, width), dtype=np.uint8)
    is_fd = np.zeros(n, dtype=np.bool_)
    counts[:] = 0
    _scan(buf, True, ts, unit, key, length, data, is_fd, counts)
    if status == PARSE_ERROR and error is None:
        error = "corrupt BLF: an object inside a container is not where the previous one ends"
    t = ts.astype(np.float64) * np.where(unit == 1, 1e-5, 1e-9) + start
    return t, key, length, data, is_fd, int(counts[1]), int(counts[2]), error
