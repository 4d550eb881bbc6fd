"""``bundle.json``, a deployment bundle's manifest: read with one-line errors naming the file, and checked to list
and hash every file of the bundle — each file in the folder (subfolders included) has its SHA-256 in ``sha256``
and every file listed there is in the folder, so nothing can be added, dropped or changed unnoticed.
"""

from __future__ import annotations

import json
import re
from pathlib import Path, PurePosixPath

from pipeline.canbus.dbc import file_sha256

MANIFEST = "bundle.json"
FORMAT = "reinvbc-bundle/1"
WEIGHTS_DIR = "registered"  #: the registered weights inside a bundle (policy.pt, config.json)
#: keys the loader uses, and their JSON types
REQUIRED: dict[str, type] = {"format": str, "h": int, "channels": list, "inputs": dict, "dbc": str, "signal_map": str,
                             "sha256": dict}
JSON_TYPES = {str: "string", int: "integer", list: "array", dict: "object"}
SHA256 = re.compile(r"[0-9a-f]{64}")
REPULL = "pull the bundle again (`reinvbc pull`)"


def bundle_files(folder: Path) -> list[str]:
    """Every file under ``folder`` but the manifest, as sorted relative POSIX paths."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                  if not p.is_dir() and p.relative_to(folder).as_posix() != MANIFEST)


def file_hashes(folder: Path) -> dict[str, str]:
    """``sha256`` of a manifest: the hex SHA-256 of every file of ``folder`` (``bundle_files``)."""
    return {name: file_sha256(folder / name) for name in bundle_files(folder)}


def read_manifest(folder: str | Path) -> dict:
    """The manifest of the bundle in ``folder``, with the keys and types the loader needs; a missing manifest is a
    ``FileNotFoundError``, a cut or invalid one a ``ValueError`` naming it."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"no bundle at {folder} (missing {MANIFEST}); make one with `reinvbc pull`")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text; {REPULL}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); the file is "
                         f"cut or damaged: {REPULL}") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: a JSON {type(doc).__name__}, not an object; {REPULL}")
    if doc.get("format") != FORMAT:
        raise ValueError(f"{path}: format {doc.get('format')!r}, expected {FORMAT!r}")
    for key, kind in REQUIRED.items():
        if key not in doc:
            raise ValueError(f"{path}: no {key!r} key; {REPULL}")
        if not isinstance(doc[key], kind) or isinstance(doc[key], bool):
            raise ValueError(f"{path}: {key!r} is {doc[key]!r}, not a JSON {JSON_TYPES[kind]}; {REPULL}")
    return doc


def check_files(folder: str | Path, manifest: dict, needed: tuple[str, ...] = ()) -> None:
    """Refuse (``ValueError`` naming the bundle's file) a bundle with a file not hashed in the manifest, a hashed
    file missing, a file whose SHA-256 differs, or one of ``needed`` not among its hashed files."""
    folder = Path(folder)
    path = folder / MANIFEST
    listed = manifest["sha256"]
    for name, sha in listed.items():
        pure = PurePosixPath(name)
        if not name or pure.is_absolute() or ".." in pure.parts or "\\" in name or name == MANIFEST:
            raise ValueError(f"{path}: 'sha256' lists {name!r}, which is not a file inside the bundle")
        if not isinstance(sha, str) or not SHA256.fullmatch(sha):
            raise ValueError(f"{path}: 'sha256' of {name!r} is {sha!r}, not a hex SHA-256")
    present = bundle_files(folder)
    for name in present:
        if name not in listed:
            raise ValueError(f"{folder / name}: in the bundle but not hashed in {MANIFEST}; every file of a bundle "
                             f"must be listed with its SHA-256: {REPULL}")
    for name in [*listed, *needed]:
        if name not in present:
            raise ValueError(f"{folder / name}: {'listed in' if name in listed else 'named by'} {MANIFEST} but not "
                             f"in the bundle; {REPULL}")
    for name in present:
        if file_sha256(folder / name) != listed[name]:
            raise ValueError(f"{folder / name}: SHA-256 differs from {MANIFEST}; the bundle was modified: {REPULL}")
