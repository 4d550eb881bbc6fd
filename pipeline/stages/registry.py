"""The policy's registered versions in MLflow: registration (``train_policy``), the version behind a policy folder
and the dynamics run and model behind a dynamics folder (both found by their files' hashes). The promotion state
``evaluate`` writes on a version: :mod:`pipeline.stages.promotion`.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import mlflow
import numpy as np

from pipeline import tracking
from pipeline.dynamics import checkpoint as dyn_checkpoint
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy

REGISTERED_MODEL = "reinvbc-policy"
#: the promotion state ``evaluate`` writes on a version (and on its run): tag ``promotion`` = ``champion`` or
#: ``challenger``, with ``promotion_reason`` (:mod:`pipeline.stages.promotion`; ``reinvbc pull`` reads them)
PROMOTION_TAG, REASON_TAG = "promotion", "promotion_reason"
CHAMPION, CHALLENGER = "champion", "challenger"


def registered(policy_dir: str | Path) -> dict | None:
    """The version of ``reinvbc-policy`` registered with the files in ``policy_dir`` (by the hashes of its weights
    and config, ``checkpoint.digests``), the runs behind it and its logged model, or None for a folder never
    registered (a bench run's)."""
    tracking.configure()
    mv = tracking.find_version(REGISTERED_MODEL, checkpoint.digests(policy_dir))
    return None if mv is None else {
        "version": int(mv.version), "run_id": mv.tags.get("train_policy_run_id", mv.run_id),
        "dynamics_run_id": mv.tags.get("dynamics_run_id", ""), "dataset_digest": mv.tags.get("dataset_digest", ""),
        "model_id": version_model(mv)}


def version_model(mv) -> str | None:
    """The id of the logged model (MLflow 3 ``LoggedModel``) behind model version ``mv``: its ``model_id``, or the
    one its source names (``models:/m-...``: the sqlite registry leaves ``model_id`` empty); None for a version
    made from another source."""
    if getattr(mv, "model_id", None):
        return mv.model_id
    source = mv.source or ""
    return source.removeprefix("models:/") if source.startswith("models:/m-") else None


def dynamics_source(dynamics: str | Path, weights: str) -> tuple[str, str | None]:
    """The ``train_dynamics`` run that wrote these weights (its ``weights_sha256`` tag) and the model it logged:
    ``(run id, model id)``. A folder written before the tag existed names its run in its config; ``unknown`` and
    None when neither says."""
    tracking.configure()
    found = tracking.find_run("train_dynamics", tracking.WEIGHTS_TAG, weights)
    if found is None:
        doc = json.loads((Path(dynamics) / dyn_checkpoint.CONFIG).read_text())
        return doc.get("mlflow_run_id", "unknown"), None
    return found, tracking.run_model(found)


def log_and_register(folder: Path, policy: Policy, tags: dict[str, str]) -> int:
    """Log the policy as a pyfunc model from code with a tensor signature; register a new version, created with
    ``tags`` and the SHA-256 of its ``policy.pt`` and ``config.json`` (``checkpoint.digests``: what ``reinvbc pull``
    and the bundles are checked against, ``deploy/anchor.py``)."""
    from mlflow.models import infer_signature

    example = np.zeros((1, policy.h, 18), np.float32)
    signature = infer_signature({"window": example}, np.zeros((1, 4), np.int64))
    code = Path(__file__).resolve().parents[1] / "policy" / "mlflow_model.py"
    digests = checkpoint.digests(folder)  # of the files as logged: a copy altered later no longer matches
    with warnings.catch_warnings():  # MLflow nags about input examples; the signature is explicit
        warnings.simplefilter("ignore", UserWarning)
        info = mlflow.pyfunc.log_model(name="policy", python_model=str(code),
                                       artifacts={"policy_dir": str(folder)}, signature=signature,
                                       pip_requirements=["torch==2.13.0", "numpy"])
    mv = mlflow.register_model(info.model_uri, REGISTERED_MODEL,
                               tags={**{k: str(v) for k, v in tags.items()}, **digests})
    return int(mv.version)
