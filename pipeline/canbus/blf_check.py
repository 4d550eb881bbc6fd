"""Is a BLF file whole? What its header states, and a walk over its containers' headers.

A logger writes the BLF header twice: a placeholder at the start (file size and object count 0, or python-can's
144-byte size), and the real one when it closes the file. A logger that was killed or lost power leaves the
placeholder: nothing then says how long the log should be, so a cut goes unnoticed by the readers. The walk
reads only the object headers (seeking over their bodies) and finds a container cut by the end of the file;
the frames it lost are estimated from its declared uncompressed size, at the bytes per frame of what was read.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from can.io.blf import FILE_HEADER_STRUCT, LOG_CONTAINER, LOG_CONTAINER_STRUCT, NO_COMPRESSION, OBJ_HEADER_BASE_STRUCT


@dataclass
class BlfLayout:
    """A BLF file's header facts and where (if anywhere) its last object is cut."""

    header_size: int
    declared_size: int  #: bytes, 0 or the header's size when never finalised
    declared_objects: int
    file_size: int  #: bytes on disk
    cut_at: int | None = None  #: byte offset of the object the end of the file cuts
    lost_bytes: int = 0  #: uncompressed bytes of that container not in the file
    total_bytes: int = 0  #: uncompressed bytes of all containers, as their headers declare

    @property
    def finalised(self) -> bool:
        """The header was rewritten at close (False: the logger never closed the file)."""
        return self.declared_objects > 0 or self.declared_size > self.header_size \
            or self.file_size <= self.header_size


@dataclass
class BlfCheck:
    """What :func:`check_blf` found: the truncation (``error``, where, frames cut) and warnings."""

    error: str | None = None
    byte_position: int | None = None
    cut_frames: int | None = None  #: frames lost to the cut (exact from the header, else estimated)
    unfinalised: str | None = None  #: the warning for a header the logger never finalised
    notes: list[str] = field(default_factory=list)


def blf_header(head: bytes) -> tuple:
    """The unpacked file header; ``ValueError`` (not ``struct.error``) for a file that is not a BLF log."""
    if len(head) < FILE_HEADER_STRUCT.size:
        raise ValueError(f"not a BLF log: {len(head)} bytes, shorter than the {FILE_HEADER_STRUCT.size}-byte header")
    header = FILE_HEADER_STRUCT.unpack(head[: FILE_HEADER_STRUCT.size])
    if header[0] != b"LOGG":
        raise ValueError("not a BLF log: no LOGG signature at its start")
    return header


def blf_layout(path: str | Path) -> BlfLayout:
    """Header facts and the container walk of ``path``; ``ValueError`` for an unreadable header."""
    with open(path, "rb") as f:
        header = blf_header(f.read(FILE_HEADER_STRUCT.size))
        lay = BlfLayout(header[1], header[10], header[12], os.fstat(f.fileno()).st_size)
        pos, base = lay.header_size, OBJ_HEADER_BASE_STRUCT.size
        while pos < lay.file_size:
            f.seek(pos)
            raw = f.read(base + LOG_CONTAINER_STRUCT.size)
            if len(raw) < base:
                lay.cut_at = pos
                break
            signature, _, _, obj_size, obj_type = OBJ_HEADER_BASE_STRUCT.unpack_from(raw)
            if signature != b"LOBJ" or obj_size < base:
                break  # not a cut: the readers report the corrupt object themselves
            if obj_type == LOG_CONTAINER and len(raw) == base + LOG_CONTAINER_STRUCT.size:
                method, usize = LOG_CONTAINER_STRUCT.unpack_from(raw, base)
                lay.total_bytes += usize
                if pos + obj_size > lay.file_size:
                    lay.cut_at, lay.lost_bytes = pos, usize - _recovered(f.read(), method)
                    break
            elif pos + obj_size > lay.file_size:
                lay.cut_at = pos
                break
            pos += obj_size + obj_size % 4  # padding, as the writers add it
    return lay


def _recovered(body: bytes, method: int) -> int:
    """Uncompressed bytes readable from the part of a container body that is in the file."""
    if method == NO_COMPRESSION:
        return len(body)
    try:
        return len(zlib.decompressobj().decompress(body))
    except zlib.error:
        return 0


def check_blf(path: str | Path, n_seen: int) -> BlfCheck:
    """Truncation and an unfinalised header of BLF ``path``, whose readers saw ``n_seen`` objects."""
    out = BlfCheck()
    try:
        lay = blf_layout(path)
    except (ValueError, OSError, struct.error) as exc:
        out.error, out.byte_position = str(exc), 0
        return out
    if not lay.finalised:
        out.unfinalised = ("BLF header never finalised (no file size or object count: the logger did not "
                           "close the file); frames it had not written yet are missing, how many is unknown")
    if lay.finalised and lay.declared_size > lay.file_size:
        out.cut_frames = max(lay.declared_objects - n_seen, 0)
        out.error = (f"truncated: header declares {lay.declared_size} bytes, file has {lay.file_size}; "
                     f"{out.cut_frames} of {lay.declared_objects} frames cut")
        out.byte_position = lay.file_size
    elif lay.finalised and lay.declared_objects and n_seen < lay.declared_objects:
        out.cut_frames = lay.declared_objects - n_seen
        out.error = f"truncated: header declares {lay.declared_objects} objects, read {n_seen}"
    elif lay.cut_at is not None:
        read = lay.total_bytes - lay.lost_bytes
        out.cut_frames = round(n_seen * lay.lost_bytes / read) if read > 0 else 0
        out.error = (f"truncated: the object at byte {lay.cut_at} is cut by the end of the file; about "
                     f"{out.cut_frames} frames cut" + ("" if lay.finalised else " there (more may have followed)"))
        out.byte_position = lay.file_size
    if lay.finalised and lay.declared_size and lay.declared_size < lay.file_size:
        out.notes.append(f"{lay.file_size - lay.declared_size} trailing bytes after the declared end")
    return out
