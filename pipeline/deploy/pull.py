"""``reinvbc pull``: a registered policy version (by alias or number) from the MLflow registry to a verified
deployment bundle, with the states it is verified on taken from recorded data (the decoded dataset). Only a
version that passed promotion is pulled unless forced (``deploy/registry.py``). The downloaded weights must match
the hashes recorded at registration (``deploy/anchor.py``) before they are loaded; the bundle carries them and
names the version they were registered as.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import mlflow
import numpy as np

from pipeline import tracking
from pipeline.canbus.signalmap import load_signal_map
from pipeline.deploy.anchor import UntracedError, allow, bundle_tag, check_registered
from pipeline.deploy.bundle import Registered, write_bundle
from pipeline.deploy.manifest import MANIFEST
from pipeline.deploy.registry import check_promoted, resolve
from pipeline.policy import checkpoint
from pipeline.stages.registry import PROMOTION_TAG, REASON_TAG, REGISTERED_MODEL

VERIFY_STATES = 4096  #: recorded states the exports are checked on


def recorded_states(decoded: str | Path, h: int, n: int = VERIFY_STATES, seed: int = 0) -> np.ndarray:
    """``n`` h-step windows ``(n, h, 18)`` of recorded observations from every split of a decoded dataset."""
    from pipeline.dataset import read_manifest
    from pipeline.dynamics.data import load_split

    splits = sorted(set(read_manifest(decoded)["split"]))
    eps = [load_split(decoded, s) for s in splits]
    rng = np.random.default_rng(seed)
    pool = [(e, i, t) for e in eps for i in range(len(e)) for t in range(h - 1, int(e.length[i]))]
    if not pool:
        raise ValueError(f"{decoded}: no episode is {h} samples long")
    pick = rng.choice(len(pool), size=n, replace=len(pool) < n)
    return np.stack([pool[k][0].obs[pool[k][1], pool[k][2] - h + 1:pool[k][2] + 1].numpy() for k in pick])


def pull(out: str | Path, alias: str | None = "champion", version: int | None = None,
         decoded: str | Path = "data/decoded", signals: str | Path = "data/dbc/signals.yaml",
         n_states: int = VERIFY_STATES, unverified: bool = False, force: bool = False) -> dict:
    """Fetch the registered policy (one that did not pass promotion only with ``force``, then with a warning),
    check its weights against the registry's hashes (``unverified``: warn instead of refusing), export and verify
    it, write the bundle to ``out``; returns the manifest."""
    if tracking.store_missing():
        raise FileNotFoundError(f"no registry at {tracking.store_label()}: run in the project's folder (where `dvc "
                                "repro` ran), set REINVBC_HOME to it, or MLFLOW_TRACKING_URI to the team's server")
    tracking.configure()
    mv = resolve(REGISTERED_MODEL, alias, version)
    unpromoted = check_promoted(mv, force)
    client = mlflow.MlflowClient()
    run = client.get_run(mv.run_id) if mv.run_id else None
    smap = load_signal_map(signals)
    uri = f"models:/{mv.name}/{mv.version}"
    with tempfile.TemporaryDirectory() as tmp:
        local = Path(mlflow.artifacts.download_artifacts(artifact_uri=uri, dst_path=tmp))
        folders = sorted((p.parent for p in local.rglob(checkpoint.CONFIG)
                          if (p.parent / checkpoint.WEIGHTS).is_file()),
                         key=lambda p: len(p.parts))  # the registered policy, not the one kept beside it
        if not folders:
            raise ValueError(f"{mv.name} version {mv.version} holds no policy weights ({checkpoint.WEIGHTS})")
        where = f"{uri}/{folders[0].relative_to(local).as_posix()}"
        unchecked = None
        try:
            check_registered(folders[0], mv, where)
        except UntracedError as exc:
            unchecked = allow(exc, unverified)
        try:
            policy = checkpoint.load(folders[0])
            config = checkpoint.read_config(folders[0])
        except ValueError as exc:  # name the registry's artefact, not the temporary download
            raise ValueError(str(exc).replace(str(folders[0]), where)) from None
        provenance = {
            "registered_model": mv.name, "version": int(mv.version), "aliases": list(mv.aliases),
            "model_run_id": mv.run_id, "train_policy_run_id": mv.tags.get("train_policy_run_id", mv.run_id),
            "dynamics_run_id": mv.tags.get("dynamics_run_id", config.get("dynamics_run_id", "")),
            "dataset_digest": mv.tags.get("dataset_digest", config.get("dataset_digest", "")),
            "promotion": mv.tags.get(PROMOTION_TAG, ""), "promotion_reason": mv.tags.get(REASON_TAG, ""),
            **({"pulled_unpromoted": unpromoted} if unpromoted else {}),  # pulled with --force
            "git_commit": run.data.tags.get("git_commit", "unknown") if run else "unknown",
            "pulled_by_commit": tracking.git_commit(),
            **({"pulled_unverified": unchecked} if unchecked else {}),  # why the weights were not checked
        }
        states = recorded_states(decoded, policy.h, n_states)
        manifest = write_bundle(policy, out, states, smap.dbc_path, Path(signals), provenance,
                                Registered(mv.name, int(mv.version), folders[0]))
    if not unchecked:  # anchor this manifest (and through its hashes every file) on the version
        client.set_model_version_tag(mv.name, mv.version, bundle_tag(Path(out) / MANIFEST), str(Path(out).resolve()))
    return manifest
