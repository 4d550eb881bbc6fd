"""The decoded dataset on disk: one Parquet file per episode plus a manifest that later stages read.

Episode files hold ``t`` (s from the episode start, float64) then the canonical channels (float32) and the valve
codes (int8) on the 50 Hz grid; the Arrow schema metadata key ``reinvbc`` holds the units, provenance (source
file and its SHA-256, DBC and signal-map SHA-256) and the episode's manifest row. Written atomically.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.contract import MANIFEST_COLUMNS, UNITS
from pipeline.fileio import atomic_path

META_KEY = b"reinvbc"
EPISODES_DIR = "episodes"
MANIFEST = "manifest.parquet"


def write_episode(path: str | Path, columns: Mapping[str, np.ndarray], meta: dict[str, Any]) -> str:
    """Write one episode (columns in order, ``t`` first) atomically; returns the file's SHA-256."""
    table = pa.table(dict(columns))
    info = {"units": {c: UNITS[c] for c in columns}, **meta}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), META_KEY: json.dumps(info).encode()})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="snappy")
        digest = hashlib.sha256(tmp.read_bytes()).hexdigest()
    return digest


def read_episode(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """An episode's table and its metadata."""
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata.get(META_KEY, b"{}"))
    return table.to_pandas(), meta


def write_manifest(path: str | Path, rows: list[dict[str, Any]]) -> pd.DataFrame:
    """The manifest (one row per episode, data-contract columns first), written atomically."""
    df = pd.DataFrame(rows)
    extra = [c for c in df.columns if c not in MANIFEST_COLUMNS]
    df = df.reindex(columns=[*MANIFEST_COLUMNS, *extra])
    if len(df):
        df = df.sort_values("episode_id", kind="stable").reset_index(drop=True)
    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
    return df


def read_manifest(root: str | Path) -> pd.DataFrame:
    """The manifest of a decoded dataset folder, with a clear error when the folder is not one."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"no decoded dataset at {root} (missing {MANIFEST}); run `reinvbc decode` first")
    return pd.read_parquet(path)


def dataset_digest(manifest: pd.DataFrame) -> str:
    """SHA-256 over the episodes' ids and file hashes: changes whenever any episode's bytes change."""
    h = hashlib.sha256()
    for eid, sha in zip(manifest["episode_id"], manifest["file_sha256"], strict=True):
        h.update(f"{eid} {sha}\n".encode())
    return h.hexdigest()
