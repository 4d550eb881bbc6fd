"""MLflow in one place: a sqlite store and a file artefact root inside the project, telemetry off.

Backend ``sqlite:///<root>/mlflow.db``, artefacts under ``<root>/mlruns/`` (the experiment is created with that
artifact location), one experiment ``reinvbc``; or a team's server when ``MLFLOW_TRACKING_URI`` says so
(:mod:`pipeline.backend`). Every stage run gets the git commit, the stage name and its
parameters. ``<root>`` is the working directory, or ``REINVBC_HOME`` when set (tests point it at a temp dir).

Metrics go through :func:`log_metrics` (the project's dotted keys under ``/``-grouped MLflow names,
:mod:`pipeline.metric_names`); the dataset and the models a run reads are MLflow inputs (:func:`log_dataset`,
:func:`link_model`), and each run has a name that says what differs (:mod:`pipeline.run_names`) and a description.

Run ids, hosts and times live here, never in DVC outputs (the same inputs give the same files): a stage finds the
run behind an output by the output's content hash (:func:`find_run`, :func:`find_version`). Each run records
the process that owns it (``reinvbc.pid``, ``reinvbc.host``, ``reinvbc.pid_start``); a stage's start marks the
runs of processes that died without closing them FAILED (:func:`fail_orphans`).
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

from pipeline import backend  # noqa: E402
from pipeline.orphans import FAILED_TAG, fail_orphans, owner_tags  # noqa: E402,F401  (re-exported)
from pipeline.store import EXPERIMENT, relocate  # noqa: E402  (stdlib only; EXPERIMENT: the one experiment)

WEIGHTS_TAG = "weights_sha256"  #: a run's (or a model version's) weights file, by content
NOTE_TAG = "mlflow.note.content"  #: a run's description in the MLflow UI
DATASET_NAME = "reinvbc-decoded"  #: the decoded dataset, as an MLflow dataset (:func:`log_dataset`)


def project_root() -> Path:
    """Where ``mlflow.db`` and ``mlruns/`` live."""
    return Path(os.environ.get("REINVBC_HOME", os.getcwd())).resolve()


def configure(root: str | Path | None = None) -> str:
    """Point MLflow at the project's store; returns the experiment id (created on first use).

    The store is the team's when ``MLFLOW_TRACKING_URI`` names one and no ``root`` is given
    (:mod:`pipeline.backend`; the server then decides where artefacts go), else ``<root>/mlflow.db``. A store
    moved or copied here from another folder is first made to refer to ``<root>/mlruns``
    (:func:`pipeline.store.relocate`, one line on stderr when it rewrites anything).
    """
    return configure_experiment(EXPERIMENT, root)


def configure_experiment(name: str, root: str | Path | None = None) -> str:
    """:func:`configure` for experiment ``name`` (the search's trials have their own, ``reinvbc-search``)."""
    shared = None if root else backend.shared_uri(root=project_root())
    if shared:
        _use(shared)
        return _experiment(None, name)
    root = Path(root).resolve() if root else project_root()
    relocate(root)
    (root / "mlruns").mkdir(parents=True, exist_ok=True)
    _use(backend.embedded_uri(root))
    return _experiment((root / "mlruns").as_uri(), name)


def _use(uri: str) -> None:
    """``mlflow.set_tracking_uri(uri)`` without exporting it. MLflow also writes it into ``MLFLOW_TRACKING_URI`` for
    child processes, which would make this process's store the switch of every command it starts (a test's temp
    store, a server); each finds its own, so the variable stays as the user set it."""
    before = os.environ.get(backend.ENV)
    mlflow.set_tracking_uri(uri)
    if before is None:
        os.environ.pop(backend.ENV, None)
    else:
        os.environ[backend.ENV] = before


def _experiment(artifact_location: str | None, name: str = EXPERIMENT) -> str:
    """The id of experiment ``name``, created (artefacts at ``artifact_location``, None: the server's) when
    missing; a teammate's pipeline creating it at the same moment is not an error."""
    from mlflow.exceptions import MlflowException

    exp = mlflow.get_experiment_by_name(name)
    if exp is not None:
        return exp.experiment_id
    try:
        return mlflow.create_experiment(name, artifact_location=artifact_location)
    except MlflowException:
        exp = mlflow.get_experiment_by_name(name)
        if exp is None:
            raise
        return exp.experiment_id


def store_label(root: str | Path | None = None) -> str:
    """The store :func:`configure` uses, for messages: the server's address (no password) or the sqlite file."""
    shared = None if root else backend.shared_uri(root=project_root())
    if shared:
        return f"the MLflow store at {backend.redact(shared)}"
    return str((Path(root).resolve() if root else project_root()) / "mlflow.db")


def store_missing() -> bool:
    """Whether the store :func:`configure` would use is an embedded one that does not exist yet (a shared store
    is never missing: it is asked, and answers with an error, when it is not there)."""
    return backend.shared_uri(root=project_root()) is None and not (project_root() / "mlflow.db").is_file()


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
              root: str | Path | None = None, name: str | None = None,
              description: str | None = None) -> Iterator[mlflow.ActiveRun]:
    """An MLflow run for one pipeline stage, with git commit, stage name and flattened parameters logged.

    ``name``: the run's name (default ``stage``; the stages give :func:`pipeline.run_names.run_name`'s);
    ``description``: the run's description (:func:`describe`; a stage sets the full one when it ends)."""
    exp_id = configure(root)
    fail_orphans(exp_id)
    with mlflow.start_run(experiment_id=exp_id, run_name=name or stage, tags=owner_tags()) as run:
        mlflow.set_tags({"stage": stage, "git_commit": git_commit(root), **(tags or {})})
        mlflow.log_params(flatten(params))
        if description:
            describe(description)
        yield run


def nested_run(name: str, parent: mlflow.ActiveRun, tags: Mapping[str, str] | None = None,
               description: str | None = None) -> mlflow.ActiveRun:
    """A run nested in the stage's ``parent`` run (one per seed), with the owner tags from its start."""
    return child_run(name, parent.info.run_id, parent.info.experiment_id, tags, description)


def child_run(name: str, parent_run_id: str, experiment_id: str, tags: Mapping[str, str] | None = None,
              description: str | None = None) -> mlflow.ActiveRun:
    """A run nested in run ``parent_run_id``, opened in the parent's process (inside its active run) or in another
    one (a seed's Ray task), with the owner tags of the process that opens it."""
    extra = {NOTE_TAG: description} if description else {}
    return mlflow.start_run(run_name=name, nested=mlflow.active_run() is not None, parent_run_id=parent_run_id,
                            experiment_id=experiment_id, tags={**owner_tags(), **(tags or {}), **extra})


def describe(text: str) -> None:
    """Set the active run's description (Markdown; the UI shows tag ``mlflow.note.content`` as it)."""
    mlflow.set_tag(NOTE_TAG, text)


def log_metrics(values: Mapping[str, float], step: int | None = None, group: str | None = None,
                model_id: str | None = None, dataset=None) -> dict[str, float]:
    """Log ``values`` (the project's dotted keys) to the active run under their grouped MLflow names
    (:mod:`pipeline.metric_names`: ``sim.score`` -> ``car/score``); returns what was logged. ``group``: the
    section of keys without a dot; ``model_id``: the logged model the figures are of (MLflow 3 shows them on the
    model's page, and a model of another run becomes an input of this one); ``dataset``: the dataset they were
    computed on (:func:`log_dataset`)."""
    from pipeline.metric_names import mlflow_names

    named = mlflow_names(values, group)
    if named:
        mlflow.log_metrics(named, step=step, model_id=model_id, dataset=dataset)
    return named


def log_dataset(decoded: str | Path, context: str):
    """Log the decoded dataset in ``decoded`` as an input of the active run, as MLflow's dataset link (name
    ``reinvbc-decoded``, digest: the first 16 hex digits of :func:`pipeline.dataset.dataset_digest`, its rows: the
    manifest, one per episode, source: the manifest file) — the same entity for every run that reads the same
    files; returns it for :func:`log_metrics`. ``context``: what the run did with it (``decode``: wrote it,
    ``training``: fitted on it)."""
    import warnings

    from pipeline.dataset import MANIFEST, dataset_digest, read_manifest

    manifest = read_manifest(decoded)
    with warnings.catch_warnings():  # two notes of MLflow's that do not apply to a manifest read from disk:
        # a local path matches both of its local-file source types (they are one class), and its schema hint is
        # about model inputs with missing integers (a manifest has none)
        warnings.filterwarnings("ignore", "The specified dataset source can be interpreted in multiple ways")
        warnings.filterwarnings("ignore", "Hint: Inferred schema contains integer column")
        ds = mlflow.data.from_pandas(manifest, source=str((Path(decoded) / MANIFEST).resolve()),
                                     name=DATASET_NAME, digest=dataset_digest(manifest)[:16])
        mlflow.log_input(ds, context=context)
    return ds


def run_model(run_id: str) -> str | None:
    """The id of the (first) model that run ``run_id`` logged (MLflow 3 ``LoggedModel``), or None."""
    run = mlflow.MlflowClient().get_run(run_id)
    outputs = run.outputs.model_outputs if run.outputs else []
    return outputs[0].model_id if outputs else None


def link_model(model_id: str | None) -> None:
    """Record logged model ``model_id`` (of another run) as an input of the active run; nothing for None."""
    if model_id:
        from mlflow.entities import LoggedModelInput

        mlflow.log_input(model=LoggedModelInput(model_id=model_id))


def alias_version(model: str, alias: str):
    """The registered model version behind ``models:/<model>@<alias>``, or None when the alias is not set."""
    from mlflow.exceptions import MlflowException

    try:
        return mlflow.MlflowClient().get_model_version_by_alias(model, alias)
    except MlflowException:
        return None


def find_run(stage: str, tag: str, value: str) -> str | None:
    """The id of the newest finished run of ``stage`` tagged ``tag = value`` (an output's content hash), or None."""
    runs = mlflow.search_runs(experiment_names=[EXPERIMENT], output_format="list", max_results=1,
                              filter_string=f"tags.stage = '{stage}' and tags.`{tag}` = '{value}' "
                                            "and attributes.status = 'FINISHED'",
                              order_by=["attributes.start_time DESC"])
    return runs[0].info.run_id if runs else None


def find_version(model: str, tags: Mapping[str, str]):
    """The newest version of registered ``model`` carrying every tag of ``tags`` (its files' hashes), or None."""
    where = " and ".join([f"name = '{model}'", *(f"tags.`{k}` = '{v}'" for k, v in tags.items())])
    return max(mlflow.MlflowClient().search_model_versions(where), key=lambda v: int(v.version), default=None)
