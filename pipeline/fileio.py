"""Atomic outputs: every file the pipeline writes appears whole or not at all (temp file + rename); a folder
output replaces only a folder its writer wrote (never a file, never the user's own folder), never an input."""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def temp_path(path: Path) -> Path:
    """A hidden sibling of ``path`` with the same name and suffixes (writers that pick a format by suffix
    still work), for writing before the rename."""
    return path.with_name(f".partial-{uuid.uuid4().hex[:8]}-{path.name}")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temp path to write; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: str | Path, text: str) -> Path:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, obj: Any) -> Path:
    """Write JSON (indented, keys sorted) atomically."""
    return write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=float) + "\n")


def write_tensors(path: str | Path, tensors: dict[str, Any]) -> Path:
    """Save a dict of tensors with ``torch.save``, atomically, byte for byte the same for the same tensors.

    Saved to a file, ``torch.save`` names the archive's folder after the (random) temp file; saved to a buffer,
    it uses a fixed name, so the same weights give the same file (and DVC hash) run after run.
    """
    import io

    import torch

    buf = io.BytesIO()
    torch.save(tensors, buf)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())
    return Path(path)


MARKER = ".reinvbc-output"  #: written into every folder whose writer names no file of its own (``atomic_dir``)
PROTECTED = (".git", ".dvc", "params.yaml", "dvc.yaml")  #: a folder holding one of these is never replaced


def check_apart(out: str | Path, inputs: Iterable[str | Path], what: str = "the output") -> None:
    """Raise ``ValueError`` when ``out`` is, contains or lies inside one of ``inputs`` (files or folders): writing
    it would replace or mix with the inputs. Paths are compared resolved (links and ``..`` followed)."""
    o = Path(out).resolve()
    for item in inputs:
        p = Path(item).resolve()
        how = "is" if o == p else "contains" if o in p.parents else "lies inside" if p in o.parents else ""
        if how:
            raise ValueError(f"{what} {out} {how} the input {item}: choose a folder apart from the inputs")


def _check_replaceable(path: Path, marker: str, force: bool) -> None:
    """Refuse to put a folder at ``path`` where that would lose data: a link or file there or on the way, or a
    non-empty folder without ``marker`` (one this writer did not write) unless ``force``."""
    if path.is_symlink():
        raise ValueError(f"{path} is a symbolic link: refusing to replace it (give the folder itself)")
    for p in [path, *path.parents]:
        if os.path.lexists(p) and not p.is_dir():
            raise ValueError(f"{p} is a file, not a folder: refusing to replace it with one")
    here = Path.cwd().resolve()
    full = path.resolve()
    if full == here or full in here.parents or any((full / k).exists() for k in PROTECTED):
        raise ValueError(f"{path} holds the working folder or a project ({', '.join(PROTECTED)}): refusing to "
                         "replace it, even with --force; choose a new folder")
    if path.is_dir() and not force and not (path / marker).exists() and any(path.iterdir()):
        raise ValueError(f"{path} exists and was not written by reinvbc (it has no {marker}): refusing to replace "
                         "it and its files; choose a new folder or move this one away")


@contextmanager
def atomic_dir(path: str | Path, marker: str = MARKER, force: bool = False) -> Iterator[Path]:
    """Yield a temp folder to fill; on success it replaces ``path`` whole (the old folder is removed).

    ``marker`` is the file that says a folder is this writer's output: a manifest the writer always writes
    (``manifest.parquet``, ``bundle.json``, ...), or by default :data:`MARKER`, which is then written into the
    new folder. An existing folder is replaced only when it is empty, holds ``marker`` (so outputs written before
    markers existed, or checked out by DVC, are recognised by their manifest) or ``force`` is set; a file is never
    replaced by a folder (``ValueError`` before anything is written)."""
    path = Path(os.path.abspath(path))  # ``.`` and ``a/..`` have a name and a parent to put the temp beside
    _check_replaceable(path, marker, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.partial")
    tmp.mkdir()
    try:
        if marker == MARKER:
            (tmp / MARKER).write_text("written by reinvbc: `reinvbc` may replace this folder\n")
        yield tmp
        if not (tmp / marker).is_file():
            raise RuntimeError(f"the writer of {path} did not write its {marker}; {path} left as it was")
        _check_replaceable(path, marker, force)  # again: the work may have taken long
        old = None
        if path.exists():
            old = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.old")
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def read_artefact_config(folder: str | Path, files: tuple[str, str], fmt: str, channels: list[str], what: str
                         ) -> dict[str, Any]:
    """The JSON config of a saved model folder (``files`` = weights, config), checked: both files there, the
    expected ``format`` string, and the channel list this code uses — each failure a clear error."""
    folder = Path(folder)
    weights, config = files
    if not (folder / config).is_file() or not (folder / weights).is_file():
        raise FileNotFoundError(f"no {what} in {folder} (need {config} and {weights})")
    doc = json.loads((folder / config).read_text())
    if doc.get("format") != fmt:
        raise ValueError(f"{folder / config}: format {doc.get('format')!r}, expected {fmt!r}")
    if doc.get("channels") != channels:
        raise ValueError(f"{folder}: the {what} uses channels {doc.get('channels')}, this code has {channels}")
    return doc
