"""The iteration loop of the paper ("newly collected data from the policy is added to the dataset for the next
iteration"): the evaluation's own test runs become a raw campaign, and that campaign joins the next dataset.

1. ``write_campaign`` (the ``evaluate`` stage): the policy's in-distribution runs as raw CAN logs through the real
   DBC, each with its run sheet (``controller = reinvbc-policy/<version>``), in ``data/eval/campaign/``.
2. ``add_campaign`` (``reinvbc iterate``): copies that folder to ``data/raw/<name>/``, puts it under DVC
   (``dvc add``, as for logs from a real car) and appends ``<name>`` to ``decode.extra_campaigns`` in
   ``params.yaml`` (comments kept) — the switch that makes the next ``dvc repro`` decode it with the base
   campaign and retrain dynamics and policy on both.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

from cantools.database.can import Database
from ruamel.yaml import YAML

from pipeline.canbus.dbc import file_sha256
from pipeline.canbus.recorder import record_run, run_sheet
from pipeline.canbus.signalmap import SignalMap
from pipeline.config import load_params
from pipeline.evaluate.suites import SuiteRun
from pipeline.fileio import atomic_dir, write_json

CAMPAIGN_FILE = "campaign.json"
EVAL_LOG_START = datetime(2026, 7, 1, 9, tzinfo=timezone.utc).timestamp()  #: first evaluation log's start (s)
RUN_SPACING_S = 120.0


def campaign_name(version: int | str) -> str:
    """The raw-campaign name of a policy version's evaluation runs."""
    return f"policy_v{version}"


def write_campaign(run: SuiteRun, controller: str, folder: Path, db: Database, smap: SignalMap, version: int | str,
                   dbc_path: Path, log_format: str = "blf") -> dict:
    """Write ``controller``'s episodes of ``run`` into ``folder`` as logs + run sheets + ``campaign.json``.

    The last repetition of each scenario is marked ``val`` (when there are several), the rest ``train``."""
    trace, name = run.traces[controller], campaign_name(version)
    dbc_sha = file_sha256(dbc_path)
    sheets = []
    for sc in run.suite.scenarios:
        for rep in range(run.repetitions):
            i = run.episode(sc, rep)
            run_id = f"{name}_{sc}_{rep:02d}"
            split = "val" if run.repetitions > 1 and rep == run.repetitions - 1 else "train"
            sheet = run_sheet(trace, i, run_id=run_id, split=split, campaign=name, track=run.variant.name,
                              dbc=dbc_path.name, dbc_sha256=dbc_sha, controller=f"reinvbc-policy/{version}")
            start = EVAL_LOG_START + int(version) * 86400.0 + len(sheets) * RUN_SPACING_S
            sheets.append(record_run(trace, i, folder / f"{run_id}.{log_format}", db, smap, sheet, start))
    summary = {"campaign": name, "policy_version": int(version), "suite": run.suite.name,
               "runs": [s["run_id"] for s in sheets]}
    write_json(folder / CAMPAIGN_FILE, summary)
    return summary


def add_campaign(source: str | Path, raw_root: str | Path = "data/raw", params_path: str | Path = "params.yaml",
                 name: str | None = None, dvc: bool = True) -> Path:
    """Copy an evaluation campaign into ``raw_root/<name>``, ``dvc add`` it, and switch it on in ``params_path``.

    Refuses to overwrite an existing campaign; the params file is rewritten only after the copy succeeded."""
    source = Path(source)
    meta = source / CAMPAIGN_FILE
    if not meta.is_file():
        raise FileNotFoundError(f"{source} is not an evaluation campaign (no {CAMPAIGN_FILE}); run `dvc repro "
                                "evaluate` first")
    own = json.loads(meta.read_text())["campaign"]
    name = name or own
    dest = Path(raw_root) / name
    if dest.exists():
        raise ValueError(f"{dest} exists already; pick another --name")
    _load_params(params_path)  # a params file that cannot be switched fails before anything is copied
    with atomic_dir(dest) as tmp:
        shutil.copytree(source, tmp, dirs_exist_ok=True)
        if name != own:  # the run sheets name their campaign: keep them consistent with the folder
            for sheet in [*tmp.glob("*.json")]:
                doc = json.loads(sheet.read_text())
                if doc.get("campaign") == own:
                    write_json(sheet, doc | {"campaign": name})
    if dvc:
        res = subprocess.run([sys.executable, "-m", "dvc", "add", str(dest)], capture_output=True, text=True)
        if res.returncode:
            shutil.rmtree(dest)  # the source campaign is untouched: nothing is lost, and a retry can start over
            raise ValueError(f"`dvc add {dest}` failed, nothing changed:\n{res.stdout}{res.stderr}".rstrip())
    switch_on(params_path, name)
    return dest


def _load_params(path: str | Path):
    """A round-trip YAML (comments kept) and the document; the file is checked by ``config.load_params``."""
    load_params(path)  # the project's clear errors for a missing or malformed params file
    yaml = YAML()
    yaml.preserve_quotes = True
    yaml.width = 4096  # never re-wrap the user's lines
    return yaml, yaml.load(Path(path).read_text())


def switch_on(params_path: str | Path, name: str) -> list[str]:
    """Append ``name`` to ``decode.extra_campaigns`` (once), keeping the file's comments; returns the list."""
    yaml, doc = _load_params(params_path)
    path = Path(params_path)
    decode = doc.setdefault("decode", {})
    extra = decode.get("extra_campaigns")
    if extra is None:
        decode["extra_campaigns"] = extra = []
    if name not in extra:
        extra.append(name)
    if hasattr(extra, "fa"):
        extra.fa.set_flow_style()  # stays `[a, b]  # comment`, as written
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w") as f:
        yaml.dump(doc, f)
    tmp.replace(path)
    return list(extra)
