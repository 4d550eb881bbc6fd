"""Find raw logs and their run sheets; assign splits deterministically when no run sheet says."""

from __future__ import annotations

import hashlib
import json
import os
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
    """The run sheet beside a log (``<log>.json``), or None (also when it is not a JSON object)."""
    for cand in (log.with_name(log.name + ".json"), log.with_suffix(".json")):
        if cand.is_file():
            try:
                doc = json.loads(cand.read_bytes())
            except (json.JSONDecodeError, UnicodeDecodeError):
                return None
            return doc if isinstance(doc, dict) else None
    return None


def episode_stems(logs: list[Path]) -> dict[Path, str]:
    """The stem ``<campaign>.<name>`` of each log's episode ids (``<stem>.<j>``), unique over ``logs``.

    ``name`` is the file name up to its first dot, unless logs of one campaign share it (``good.blf`` and
    ``good.asc``; ``carA/stop.blf`` and ``carB/stop.log``): those are named by their path below their common
    folder, ``carA_stop``, and with the suffixes where the folders do not tell them apart, ``good_blf``. The
    campaign is the run sheet's, else the log's folder. Raises ``ValueError`` for logs that cannot be told apart.
    """
    groups: dict[tuple[str, str], list[Path]] = {}
    for log in logs:
        campaign = str((run_sheet_of(log) or {}).get("campaign", log.parent.name))
        groups.setdefault((campaign, log.name.split(".")[0]), []).append(log)
    stems: dict[Path, str] = {}
    for (campaign, name), group in groups.items():
        names = [name] if len(group) == 1 else _names_apart(group)
        stems.update((log, f"{campaign}.{n}") for log, n in zip(group, names, strict=True))
    seen: dict[str, Path] = {}
    for log, stem in stems.items():
        if stem in seen:
            raise ValueError(f"episode ids of {seen[stem]} and {log} collide ({stem}): rename one of the logs")
        seen[stem] = log
    return stems


def _names_apart(group: list[Path]) -> list[str]:
    """Names of logs that share a stem: their folders below the common one and the stem, else the whole path."""
    full = [p.resolve() for p in group]
    common = Path(os.path.commonpath([p.parent for p in full]))
    rel = [p.relative_to(common) for p in full]
    names = ["_".join((*r.parent.parts, r.name.split(".")[0])) for r in rel]
    if len(set(names)) < len(names):
        names = ["_".join((*r.parent.parts, r.name.replace(".", "_"))) for r in rel]
    return names


def deterministic_split(source_sha256: str, index: int, val_share: float) -> str:
    """``val`` for about ``val_share`` of episodes, chosen by a hash of the log's bytes and episode index."""
    h = int(hashlib.sha256(f"{source_sha256}:{index}".encode()).hexdigest()[:8], 16)
    return "val" if (h % 10_000) < val_share * 10_000 else "train"
