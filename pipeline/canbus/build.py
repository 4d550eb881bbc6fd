"""Decode many logs into one dataset folder, in parallel across cores, with one quality report.

``build_dataset`` writes ``<out>/episodes/*.parquet``, ``<out>/manifest.parquet``, ``<out>/quality.json`` and
``<out>/quality.md`` into a temporary folder that replaces ``out`` only when everything succeeded.
"""

from __future__ import annotations

import functools
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from pipeline.canbus.corpus import deterministic_split, episode_stems, run_sheet_of
from pipeline.canbus.dbc import file_sha256, load_dbc
from pipeline.canbus.decode import DecodeParams, decode_log, episode_meta
from pipeline.canbus.quality import ACCEPTED, QUARANTINED, WARNINGS, QualityReport
from pipeline.canbus.signalmap import SEGMENTATION_CHANNELS, load_signal_map
from pipeline.dataset import EPISODES_DIR, MANIFEST, dataset_digest, write_episode, write_manifest
from pipeline.fileio import atomic_dir, check_apart, write_json, write_text


@dataclass
class BuildResult:
    """What a decode run produced."""

    manifest: pd.DataFrame
    reports: list[dict[str, Any]]
    digest: str

    def counts(self) -> dict[str, int]:
        st = [r["status"] for r in self.reports]
        return {"logs": len(st), "accepted": st.count(ACCEPTED), "warnings": st.count(WARNINGS),
                "quarantined": st.count(QUARANTINED), "episodes": len(self.manifest),
                "frames": sum(r["counts"].get("frames", 0) for r in self.reports)}


@functools.lru_cache(maxsize=4)
def decode_context(dbc: str | None, signals: str, require: tuple[str, ...] = SEGMENTATION_CHANNELS):
    """The DBC, the signal map validated (with the channels ``require`` mapped) and both files' SHA-256 (cached
    per process)."""
    smap = load_signal_map(signals)
    db = load_dbc(dbc or smap.dbc_path)
    smap.validate(db, require)
    return db, smap, file_sha256(dbc or smap.dbc_path), file_sha256(signals)


def _decode_one(log: Path, stem: str, out: Path, dbc: str | None, signals: str, prm: DecodeParams, val_share: float,
                root: Path | None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """One log's manifest rows (its episodes written under ``out``) and quality report; a log whose decoding
    raises (gone or unreadable when its turn came, a decoder bug) is quarantined with the error as its reason."""
    try:
        return _decode_log(log, stem, out, dbc, signals, prm, val_share, root)
    except Exception as exc:  # noqa: BLE001  (one log's failure must not lose the others)
        return _failed(log, f"{type(exc).__name__}: {' '.join(str(exc).split())}", root)


def _decode_log(log: Path, stem: str, out: Path, dbc: str | None, signals: str, prm: DecodeParams, val_share: float,
                root: Path | None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    db, smap, dbc_sha, map_sha = decode_context(dbc, signals, prm.required_channels)
    res = decode_log(log, db, smap, prm)
    report = res.report.as_dict()
    report["path"] = _rel(log, root)
    if res.report.status == QUARANTINED:
        return [], report
    sha = file_sha256(log)
    sheet = run_sheet_of(log) or {}
    campaign = sheet.get("campaign", log.parent.name)
    rows = []
    for j, (a, df) in enumerate(res.episodes):
        eid = f"{stem}.{'s' if a.kind == 'segment' else ''}{j}"
        meta = episode_meta(res, j)
        row = {
            "episode_id": eid, "source_file": _rel(log, root), "source_sha256": sha,
            "vehicle": sheet.get("vehicle", smap.vehicle), "scenario": sheet.get("scenario", "unknown"),
            "surface": sheet.get("surface", "unknown"),
            "v0_kmh": float(df["v"][a.onset - a.start]) if "v" in df else float("nan"),
            "controller": sheet.get("controller", "unknown"), "seed": int(sheet.get("seed", -1)),
            "split": sheet.get("split") or deterministic_split(sha, j, val_share), "campaign": campaign,
            "n_samples": meta["n_samples"], "quality_flags": ";".join(report["warnings"]),
            "path": f"{EPISODES_DIR}/{eid}.parquet", "kind": meta["kind"], "t0_log_s": meta["t0_log_s"],
            "t0_epoch": meta["t0_epoch"], "t0_source": meta["t0_source"], "onset_s": meta["onset_s"],
            "stop_s": meta["stop_s"], "dbc_sha256": dbc_sha, "signal_map_sha256": map_sha,
        }
        row["file_sha256"] = write_episode(out / row["path"], df, {"episode": row, "grid_dt_s": 0.02,
                                                                   "resampling": "causal zero-order hold"})
        rows.append(row)
    return rows, report


def _decode_here(job, logs: list[Path], stems: dict[Path, str], workers: int, progress: bool) -> list:
    """``job(log, stem)`` for every log on this machine, in ``workers`` processes, in the logs' order."""
    bar = tqdm(total=len(logs), desc="decode", unit="log", disable=not progress)
    results = []
    if workers > 1 and len(logs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for r in pool.map(job, logs, [stems[p] for p in logs], chunksize=max(1, len(logs) // (4 * workers))):
                results.append(r)
                bar.update()
    else:
        for log in logs:
            results.append(job(log, stems[log]))
            bar.update()
    bar.close()
    return results


def _failed(log: Path, error: str, root: Path | None) -> tuple[list, dict[str, Any]]:
    """The quarantine report of a log whose decode task failed (raised, or lost its worker): no episode."""
    report = QualityReport(file=str(log), fatal=[f"decoding failed: {error}"]).as_dict()
    report["path"] = _rel(log, root)
    return [], report


def _rel(p: Path, root: Path | None) -> str:
    try:
        return str(p.resolve().relative_to(root.resolve())) if root else str(p)
    except ValueError:
        return str(p)


def build_dataset(logs: list[Path], out: str | Path, signals: str | Path, dbc: str | Path | None = None,
                  prm: DecodeParams | None = None, workers: int = 1, val_share: float = 1 / 6,
                  strict: bool = False, root: Path | None = None, progress: bool = True,
                  force: bool = False, ray: str | None = None) -> BuildResult:
    """Decode ``logs`` into ``out``. Fails (``ValueError``) when no log is usable, or with ``strict`` when any
    log is quarantined; the old ``out`` is then left as it was. ``out`` must not be or hold an input, and an
    existing ``out`` must be a dataset (``manifest.parquet``) unless ``force``.

    ``workers``: processes on this machine; ``ray``: the address of a Ray cluster to fan the logs out on instead
    (:mod:`pipeline.fanout`; the same files byte for byte). A log whose decoding raises, or whose Ray worker
    dies, is quarantined with the error as its reason; the others are kept."""
    if not logs:
        raise ValueError("no CAN logs to decode")
    prm = prm or DecodeParams()
    _, smap, _, _ = decode_context(str(dbc) if dbc else None, str(signals), prm.required_channels)  # before workers
    check_apart(out, [*logs, signals, dbc or smap.dbc_path])
    stems = episode_stems(logs)
    with atomic_dir(out, marker=MANIFEST, force=force) as tmp:
        (tmp / EPISODES_DIR).mkdir()
        job = functools.partial(_decode_one, out=tmp, dbc=str(dbc) if dbc else None, signals=str(signals),
                                prm=prm, val_share=val_share, root=root)
        if ray:
            from pipeline.fanout import Failed, fan_out

            done = fan_out(job, [(log, stems[log]) for log in logs], ray, desc="decode", progress=progress)
            results = [_failed(r.item[0], r.error, root) if isinstance(r, Failed) else r for r in done]
        else:
            results = _decode_here(job, logs, stems, workers, progress)
        rows = [row for rs, _ in results for row in rs]
        reports = [rep for _, rep in results]
        manifest = write_manifest(tmp / MANIFEST, rows)
        result = BuildResult(manifest, reports, dataset_digest(manifest) if len(manifest) else "")
        write_json(tmp / "quality.json", {"summary": result.counts(), "digest": result.digest, "logs": reports})
        write_text(tmp / "quality.md", quality_markdown(result))
        usable = [r for r in reports if r["status"] != QUARANTINED]
        if not usable:
            raise ValueError("no usable log: every log was quarantined (see the reasons above)\n"
                             + "\n".join(f"  {r['path']}: {'; '.join(r['reasons'])}" for r in reports))
        if strict and len(usable) < len(reports):
            raise ValueError("--strict: quarantined logs\n" + "\n".join(
                f"  {r['path']}: {'; '.join(r['reasons'])}" for r in reports if r["status"] == QUARANTINED))
    return result


def quality_markdown(result: BuildResult) -> str:
    """The quality report as a readable table, then each log's message periods with their source
    (``ESP_21 28.0 ms (log)``; a stated period with the log's median beside it)."""
    c = result.counts()
    what = "segments" if any("segments" in r["counts"] for r in result.reports) else "episodes"
    lines = [f"# Decode quality report\n\n{c['logs']} logs: {c['accepted']} accepted, {c['warnings']} accepted "
             f"with warnings, {c['quarantined']} quarantined; {c['episodes']} {what} from {c['frames']} frames.\n",
             f"| log | status | frames | {what} | reasons / warnings |", "|---|---|---|---|---|"]
    for r in result.reports:
        why = [f"no episode: {r['no_episode']}"] if r.get("no_episode") else []
        notes = "; ".join(r["reasons"] + why + r["warnings"]).replace("|", "/") or "-"
        lines.append(f"| {r['path']} | {r['status']} | {r['counts'].get('frames', 0)} | "
                     f"{r['counts'].get('episodes', 0)} | {notes} |")
    lines += ["", "## Message periods", "", "Per log, each message's period and where it came from (map, dbc, log or "
              "default; the log's median beside a stated one).", ""]
    for r in result.reports:
        periods = [period_text(name, p) for name, p in r.get("periods", {}).items()]
        lines.append(f"- {r['path']}: {', '.join(periods) or 'none measured'}")
    return "\n".join(lines) + "\n"


def period_text(name: str, p: dict[str, Any]) -> str:
    """``ESP_21 28.0 ms (log)``, ``ESP_19 20.0 ms (map; log median 28.1 ms)`` from a ``Period.as_dict()``."""
    med = p.get("log_median_ms")
    beside = f"; log median {med:.1f} ms" if p["source"] != "log" and med is not None else ""
    return f"{name} {p['period_ms']:.1f} ms ({p['source']}{beside})"
