"""MLflow in one place: a sqlite store and a file artefact root inside the project, telemetry off.

Backend ``sqlite:///<root>/mlflow.db``, artefacts under ``<root>/mlruns/`` (the experiment is created with that
artifact location), one experiment ``reinvbc``. Every stage run gets the git commit, the stage name and its
parameters. ``<root>`` is the working directory, or ``REINVBC_HOME`` when set (tests point it at a temp dir).
"""

from __future__ import annotations

import json
import os
import subprocess
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

OFFLINE_ENV = {"MLFLOW_DISABLE_TELEMETRY": "true", "DO_NOT_TRACK": "1", "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false"}
for _k, _v in OFFLINE_ENV.items():
    os.environ.setdefault(_k, _v)

import mlflow  # noqa: E402  (telemetry must be off before import)

EXPERIMENT = "reinvbc"


def project_root() -> Path:
    """Where ``mlflow.db`` and ``mlruns/`` live."""
    return Path(os.environ.get("REINVBC_HOME", os.getcwd())).resolve()


def configure(root: str | Path | None = None) -> str:
    """Point MLflow at the project's store; returns the experiment id (created on first use)."""
    root = Path(root).resolve() if root else project_root()
    (root / "mlruns").mkdir(parents=True, exist_ok=True)
    mlflow.set_tracking_uri(f"sqlite:///{root / 'mlflow.db'}")
    exp = mlflow.get_experiment_by_name(EXPERIMENT)
    if exp is None:
        return mlflow.create_experiment(EXPERIMENT, artifact_location=(root / "mlruns").as_uri())
    return exp.experiment_id


def git_commit(root: str | Path | None = None) -> str:
    """The checked-out commit (``+dirty`` when the tree has changes), or ``unknown`` outside git."""
    cwd = str(root or project_root())
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested parameters as MLflow's flat ``a.b.c`` keys with string values."""
    out: dict[str, str] = {}
    for key, val in params.items():
        name = f"{prefix}{key}"
        if isinstance(val, Mapping):
            out.update(flatten(val, name + "."))
        else:
            out[name] = json.dumps(val) if isinstance(val, list | tuple) else str(val)
    return out


@contextmanager
def stage_run(stage: str, params: Mapping[str, Any], tags: Mapping[str, str] | None = None,
              root: str | Path | None = None) -> Iterator[mlflow.ActiveRun]:
    """An MLflow run for one pipeline stage, with git commit, stage name and flattened parameters logged."""
    exp_id = configure(root)
    with mlflow.start_run(experiment_id=exp_id, run_name=stage) as run:
        mlflow.set_tags({"stage": stage, "git_commit": git_commit(root), **(tags or {})})
        mlflow.log_params(flatten(params))
        yield run


def alias_version(model: str, alias: str):
    """The registered model version behind ``models:/<model>@<alias>``, or None when the alias is not set."""
    from mlflow.exceptions import MlflowException

    try:
        return mlflow.MlflowClient().get_model_version_by_alias(model, alias)
    except MlflowException:
        return None
