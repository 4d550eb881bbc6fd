"""A relocatable MLflow store: the project's ``mlflow.db`` follows its checkout when the folder is moved or copied.

MLflow records absolute artefact paths in the sqlite store: the experiment's ``file://<root>/mlruns``, every
run's ``artifact_uri``, every logged model's ``artifact_location``, every model version's ``storage_location``
(and the Default experiment's plain ``<root>/mlruns/0``). A checkout moved or copied elsewhere would read, and
write, the artefacts of the old place. :func:`relocate` notices that the store's recorded artefact root is not
``<root>/mlruns`` and rewrites every text value starting with the old root (its ``file://`` URI or its plain
path) to start with the new one, in one sqlite transaction.

Each checkout owns its artefacts: the rewrite is made when the old place is gone (a move), and when it still
exists but ``<root>/mlruns`` holds every artefact folder the store refers to (a whole copy, ``cp -a``; the old
checkout is not touched, and the copy stops writing into it). When the old place still exists and this checkout
lacks some of its artefacts (only ``mlflow.db`` was copied), nothing is rewritten and :class:`StoreMovedError`
says what to copy: rewriting would hide those artefacts, and leaving the paths would let this checkout write into
the other one's ``mlruns/``.
"""

from __future__ import annotations

import os
import sqlite3
import sys
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

EXPERIMENT = "reinvbc"  #: the project's one MLflow experiment (``pipeline.tracking.EXPERIMENT`` is this)


class StoreMovedError(ValueError):
    """The store refers to another checkout's artefacts that this checkout does not have."""


@dataclass(frozen=True)
class Move:
    """A store whose recorded artefact root (``old_uri``, ``old_path``) differs from the checkout's."""

    old_uri: str  #: as recorded, e.g. ``file:///old/clone/mlruns``
    old_path: Path  #: the same as a local path
    new_uri: str  #: ``file://<root>/mlruns``
    new_path: Path  #: ``<root>/mlruns``


def recorded_root(con: sqlite3.Connection) -> str | None:
    """The artefact location recorded for the project's experiment, or None (no experiment, or no MLflow schema)."""
    try:
        row = con.execute("SELECT artifact_location FROM experiments WHERE name = ?", (EXPERIMENT,)).fetchone()
    except sqlite3.OperationalError:  # an empty or non-MLflow database: MLflow creates its tables later
        return None
    return row[0] if row and row[0] else None


def _same_dir(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are the same existing folder (symlinks, bind mounts), or the same path."""
    try:
        return a == b or os.path.samefile(a, b)
    except OSError:
        return False


def detect(con: sqlite3.Connection, root: Path) -> Move | None:
    """The move to undo for checkout ``root``, or None when the store already points at ``<root>/mlruns`` (or at
    something that is not a local ``file:`` folder, which is left alone)."""
    old_uri = recorded_root(con)
    if old_uri is None:
        return None
    parsed = urlparse(old_uri)
    if parsed.scheme not in ("file", "") or parsed.netloc not in ("", "localhost"):
        return None
    old_path = Path(unquote(parsed.path))
    new_path = root / "mlruns"
    if _same_dir(old_path, new_path):
        return None
    return Move(old_uri.rstrip("/"), old_path, new_path.as_uri(), new_path)


def _text_columns(con: sqlite3.Connection) -> list[tuple[str, str]]:
    """Every (table, column) of the store that may hold text, MLflow's bookkeeping table excepted."""
    cols = []
    for (table,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"):
        if table == "alembic_version":
            continue
        for _, col, decl, *_ in con.execute(f'PRAGMA table_info("{table}")'):
            if not any(t in decl.upper() for t in ("INT", "REAL", "FLOA", "DOUB", "BLOB", "BOOL")):
                cols.append((table, col))
    return cols


def referenced(con: sqlite3.Connection, move: Move) -> list[str]:
    """The artefact folders (relative to the old root) that the store's runs and logged models refer to."""
    rels = set()
    for sql in ("SELECT artifact_uri FROM runs", "SELECT artifact_location FROM logged_models"):
        try:
            values = [v for (v,) in con.execute(sql) if isinstance(v, str)]
        except sqlite3.OperationalError:  # an older schema without that table
            continue
        for v in values:
            for prefix in (move.old_uri + "/", str(move.old_path) + "/"):
                if v.startswith(prefix):
                    rels.add(unquote(v[len(prefix):]) if prefix == move.old_uri + "/" else v[len(prefix):])
    return sorted(rels)


def missing_here(con: sqlite3.Connection, move: Move) -> list[str]:
    """Artefact folders that exist at the old place but not under ``<root>/mlruns``."""
    return [r for r in referenced(con, move) if (move.old_path / r).exists() and not (move.new_path / r).exists()]


def rewrite(con: sqlite3.Connection, move: Move) -> int:
    """Rewrite every text value starting with the old root (URI or plain path, whole path segments only) to start
    with the new one; returns the number of values changed. The caller holds the transaction."""
    pairs = [(move.old_uri, move.new_uri), (str(move.old_path), str(move.new_path))]
    changed = 0
    for table, col in _text_columns(con):
        for old, new in pairs:
            n = len(old)
            cur = con.execute(
                f'UPDATE "{table}" SET "{col}" = ? || substr("{col}", ?) '
                f'WHERE typeof("{col}") = \'text\' AND ("{col}" = ? OR substr("{col}", 1, ?) = ?)',
                (new, n + 1, old, n + 1, old + "/"))
            changed += cur.rowcount
    return changed


def relocate(root: str | Path, quiet: bool = False) -> int:
    """Make ``<root>/mlflow.db`` refer to ``<root>/mlruns`` when the checkout was moved or copied; returns the
    number of values rewritten (0 when nothing had to change or there is no store yet).

    Raises :class:`StoreMovedError` when the old place is another live checkout whose artefacts this one lacks.
    """
    root = Path(root).resolve()
    db = root / "mlflow.db"
    if not db.is_file():
        return 0
    con = sqlite3.connect(db, timeout=60, isolation_level=None)
    try:
        if detect(con, root) is None:  # the common case: one read, no lock
            return 0
        con.execute("BEGIN IMMEDIATE")  # then look again under the write lock (another process may have done it)
        move = detect(con, root)
        if move is None:
            con.execute("ROLLBACK")
            return 0
        lost = missing_here(con, move)
        if lost and move.old_path.exists():
            con.execute("ROLLBACK")
            raise StoreMovedError(
                f"{db} keeps its artefacts in {move.old_path}, another checkout, and {len(lost)} of them are not in "
                f"{move.new_path} (e.g. {lost[0]}); copy them first (cp -a {move.old_path}/. {move.new_path}/) "
                f"or remove {db} to start a new store")
        changed = rewrite(con, move)
        con.execute("COMMIT")
    except BaseException:
        if con.in_transaction:
            con.execute("ROLLBACK")
        raise
    finally:
        con.close()
    if not quiet:
        print(f"reinvbc: the MLflow store moved: {changed} artefact paths rewritten from {move.old_path} to "
              f"{move.new_path}", file=sys.stderr)
    return changed
