"""Stage ``decode``: raw CAN logs → validated 50 Hz Parquet dataset with manifest and quality report.

Outputs ``data/decoded/`` and ``metrics/decode.json``; one MLflow run (``decode <n> logs [params <digest>]``, with
a description) with the parameters, the build's quality counts (``quality/``; per log: the ``quality/quality.json``
artefact), the dataset digest, the quality report and the manifest as an MLflow dataset (``reinvbc-decoded``, the
input the training runs link to).
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline import recovery
from pipeline.canbus.build import BuildResult, build_dataset
from pipeline.canbus.corpus import find_logs
from pipeline.config import DecodeConfig
from pipeline.dataset import MANIFEST
from pipeline.fanout import ENV as RAY_ENV
from pipeline.fileio import check_apart, write_json


@recovery.claims("out", "metrics_path")
def run(inputs: list[str | Path], cfg: DecodeConfig, out: str | Path, metrics_path: str | Path | None = None,
        track: bool = True, params_logged: dict | None = None, force: bool = False,
        ray: str | None = None) -> BuildResult:
    """Decode every log under ``inputs`` into ``out``; returns the build result. ``out`` may not be, hold or lie
    inside an input; an existing ``out`` that is not a decoded dataset is replaced only with ``force``.

    ``cfg.extra_campaigns`` adds campaign folders beside the first input (``data/raw/<name>``: the iteration
    loop's evaluation campaigns). Log paths in the manifest are relative to the folders' common parent. ``ray``
    (default: ``$REINVBC_RAY_ADDRESS``): a Ray cluster to fan the logs out on (:mod:`pipeline.fanout`)."""
    inputs = [Path(i) for i in inputs]
    for name in cfg.extra_campaigns:
        folder = inputs[0].parent / name
        if not folder.is_dir():
            raise FileNotFoundError(f"decode.extra_campaigns names {name!r} but {folder} does not exist (add it "
                                    "with `reinvbc iterate`, or `dvc pull` it)")
        if folder not in inputs:
            inputs.append(folder)
    check_apart(out, inputs)
    if metrics_path:
        check_apart(metrics_path, [*inputs, out, cfg.signals], "the metrics file")
    logs = find_logs(inputs)
    parents = {i.parent for i in inputs}
    root = parents.pop() if len(parents) == 1 and all(i.is_dir() for i in inputs) else None
    result = build_dataset(logs, out, cfg.signals, cfg.dbc, cfg.params, workers=cfg.workers,
                           val_share=cfg.val_share, strict=cfg.strict, root=root, force=force,
                           ray=ray or os.environ.get(RAY_ENV) or None)
    counts = result.counts()
    if metrics_path:
        write_json(metrics_path, counts)
    if track:  # MLflow (~1.5 s to import) loads only when the run is tracked
        import mlflow

        from pipeline import run_names, tracking

        section = params_logged or {"decode": cfg.as_params()}
        with tracking.stage_run("decode", section, tags={"dataset_digest": result.digest},
                                name=f"decode {counts['logs']} logs [params {run_names.params_digest(section)}]"):
            tracking.log_metrics(counts, group="quality")
            out = Path(out)
            mlflow.log_artifact(str(out / "quality.json"), artifact_path="quality")
            mlflow.log_artifact(str(out / "quality.md"), artifact_path="quality")
            mlflow.log_artifact(str(out / MANIFEST), artifact_path="dataset")
            if len(result.manifest):
                tracking.log_dataset(out, context="decode")
            tracking.describe(
                f"Decoded {counts['logs']} logs from {', '.join(f'`{i}`' for i in inputs)}: {counts['accepted']} "
                f"accepted, {counts['warnings']} with warnings, {counts['quarantined']} quarantined; "
                f"{counts['episodes']} episodes on the 50 Hz grid in `{out}` (manifest, `quality.md`), dataset "
                f"`{tracking.DATASET_NAME}` digest `{result.digest[:16]}`"
                + (f"; counts in `{metrics_path}`." if metrics_path else "."))
    return result
