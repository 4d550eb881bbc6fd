"""Find raw logs and their run sheets; assign splits deterministically when no run sheet says."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from pipeline.canbus.logs import READ_FORMATS, log_format


def find_logs(inputs: list[str | Path]) -> list[Path]:
    """Every readable log under the given files and folders (recursively), sorted; unknown inputs raise."""
    out: list[Path] = []
    for item in map(Path, inputs):
        if item.is_dir():
            out += [p for p in sorted(item.rglob("*")) if p.is_file() and not p.name.startswith(".")
                    and log_format(p) in READ_FORMATS]
        elif item.is_file():
            out.append(item)
        else:
            raise FileNotFoundError(f"no such log or folder: {item}")
    return sorted(dict.fromkeys(out))


def run_sheet_of(log: Path) -> dict[str, Any] | None:
    """The run sheet beside a log (``<log>.json``), or None."""
    for cand in (log.with_name(log.name + ".json"), log.with_suffix(".json")):
        if cand.is_file():
            try:
                return json.loads(cand.read_text())
            except json.JSONDecodeError:
                return None
    return None


def deterministic_split(source_sha256: str, index: int, val_share: float) -> str:
    """``val`` for about ``val_share`` of episodes, chosen by a hash of the log's bytes and episode index."""
    h = int(hashlib.sha256(f"{source_sha256}:{index}".encode()).hexdigest()[:8], 16)
    return "val" if (h % 10_000) < val_share * 10_000 else "train"
