"""Tracing a bundle to its registered version: the bundle's hashes anchored outside it, in the MLflow registry.

Design. At registration (``train_policy.log_and_register``) the model version is created with the SHA-256 of the
registered ``policy.pt`` and ``config.json`` as tags (``weights_sha256``, ``config_sha256``:
``checkpoint.digests``). ``reinvbc pull`` checks the downloaded weights against those tags before it loads or
exports them (:func:`check_registered`: a bit-flipped ``policy.pt`` in the artefact store is refused, where
comparing the exports with the torch policy compares two copies of the same corrupted weights). The bundle then
carries the weights byte for byte (``registered/``) and ``bundle.json`` names the model, the version and the two
hashes (``registered``). ``reinvbc control`` and ``reinvbc sil`` check before the controller starts:

(a) ``bundle.json`` lists and hashes every file of the bundle, and each file matches (``manifest.check_files``);
(b) the recorded version exists in the registry, its tags equal the recorded hashes, and those equal the hashes of
    the files in ``registered/``; and the version carries the tag ``bundle_sha256.<SHA-256 of bundle.json>`` that
    ``pull`` set when it wrote this very manifest (:func:`trace`: the DBC, the signal map, the exports and the
    settings, all hashed in ``bundle.json``, are then as pulled);
(c) the export they run computes what those weights compute, on windows drawn afresh at every start
    (``bundle.check_export``).

An export altered and re-hashed in ``bundle.json`` fails (c); weights swapped with it fail (b); a bundle not pulled
from the registry has nothing for (b). What cannot be traced — no registry at hand, the version gone, a hash that
differs, no hash recorded — is refused unless the user passes ``--unverified`` (:func:`allow`); then an
:class:`UnverifiedBundleWarning` says why, the controller's summary records it, and (a) and (c) still hold.

Limits. The anchor is the registry: whoever may write its tags and artefacts may register other weights (an MLflow
permission, not a signature; signing the manifest would be the next step). (c) compares outputs on
``bundle.STARTUP_STATES`` random windows: it catches corrupted or replaced exports (a change that moves the codes
anywhere those windows reach), not an export crafted to differ only on inputs random windows miss. A bundle without
weights and without a registered record (written outside ``pull``) has neither (b) nor (c): it runs only with
``--unverified``. ``control`` on a car without the project's registry
(``mlflow.db`` in the working folder or ``REINVBC_HOME``, or the team's server in ``MLFLOW_TRACKING_URI``) needs
``--unverified``. Versions registered before the
hashes were recorded carry no tags: register them again, or pull them with ``--unverified``.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from pipeline.deploy.manifest import MANIFEST, WEIGHTS_DIR
from pipeline.policy import checkpoint

BUNDLE_TAG = "bundle_sha256."  #: + the SHA-256 of a bundle.json ``pull`` wrote: a model-version tag (value: the folder)


def bundle_tag(manifest_file: Path) -> str:
    """The model-version tag that anchors the bundle manifest ``manifest_file`` (``BUNDLE_TAG`` + its SHA-256)."""
    from pipeline.canbus.dbc import file_sha256

    return BUNDLE_TAG + file_sha256(manifest_file)


class UntracedError(ValueError):
    """A bundle or download that cannot be traced to its registered version."""


class LoudWarning(UserWarning):
    """A warning the command line prints as one line (:func:`loud_warnings`): something used against a check."""


class UnverifiedBundleWarning(LoudWarning):
    """An untraced bundle used anyway (``--unverified``)."""


def check_registered(folder: Path, version, where: str) -> None:
    """The downloaded checkpoint ``folder`` of the registry's model ``version`` (an MLflow ``ModelVersion``)
    against the hashes recorded at its registration; ``where`` names the folder in messages."""
    got = checkpoint.digests(folder)
    for key, name in checkpoint.DIGESTS.items():
        tag = version.tags.get(key)
        if tag is None:
            raise UntracedError(f"{version.name} version {version.version} records no {key} (registered before the "
                                f"hashes were recorded): its {name} cannot be checked")
        if got[key] != tag:
            raise UntracedError(f"{where}/{name}: SHA-256 {got[key][:12]}... differs from the {key} "
                                f"({tag[:12]}...) recorded when {version.name} version {version.version} was "
                                f"registered: the registry's copy is corrupt or was modified")


def trace(folder: str | Path, manifest: dict) -> str:
    """Check (b) of the module docstring for the bundle in ``folder`` (whose files ``load_bundle`` checked); returns
    ``"<model> version <n>"`` or raises :class:`UntracedError`."""
    folder = Path(folder)
    path = folder / MANIFEST
    rec = manifest.get("registered")
    if not isinstance(rec, dict) or not isinstance(rec.get("model"), str) or type(rec.get("version")) is not int:
        raise UntracedError(f"{path}: names no registered model and version (a bundle not made by `reinvbc pull`, "
                            f"or pulled before bundles carried their registered weights)")
    model, number = rec["model"], rec["version"]
    for key, name in checkpoint.DIGESTS.items():
        listed = manifest["sha256"].get(f"{WEIGHTS_DIR}/{name}")
        if listed is None:
            raise UntracedError(f"{folder / WEIGHTS_DIR / name}: not in the bundle; the registered weights must be")
        if rec.get(key) != listed:
            raise UntracedError(f"{path}: 'registered' {key} differs from the SHA-256 of {WEIGHTS_DIR}/{name}")
    from pipeline import tracking

    db = tracking.store_label()
    if tracking.store_missing():
        raise UntracedError(f"{folder}: no registry at {db} to trace {model} version {number} to (run in the "
                            f"project's folder, set REINVBC_HOME, or MLFLOW_TRACKING_URI to the team's server)")
    tracking.configure()
    import mlflow

    try:
        registered = mlflow.MlflowClient().get_model_version(model, str(number))
    except mlflow.exceptions.MlflowException:
        raise UntracedError(f"{folder}: the registry {db} has no {model} version {number}") from None
    for key, name in checkpoint.DIGESTS.items():
        tag = registered.tags.get(key)
        if tag is None:
            raise UntracedError(f"{folder}: {model} version {number} records no {key} (registered before the "
                                f"hashes were recorded)")
        if tag != rec[key]:
            raise UntracedError(f"{folder / WEIGHTS_DIR / name}: SHA-256 differs from the {key} of {model} "
                                f"version {number} in the registry {db}: not the registered {name}")
    if bundle_tag(path) not in registered.tags:
        raise UntracedError(f"{path}: not the manifest `reinvbc pull` wrote for {model} version {number} (its "
                            f"DBC, signal map, exports or settings changed after the pull): pull it again")
    return f"{model} version {number}"


def allow(error: UntracedError, unverified: bool) -> str:
    """Refuse (raise ``error``, with the way out) unless ``unverified``; then warn and return the reason."""
    if not unverified:
        raise UntracedError(f"{error}; refused: pass --unverified to use it anyway") from None
    warnings.warn(f"UNVERIFIED: {error}; used anyway (--unverified)", UnverifiedBundleWarning, stacklevel=3)
    return str(error)


@contextmanager
def loud_warnings(prefix: str) -> Iterator[None]:
    """Every :class:`LoudWarning` inside (an unverified bundle, a version pulled unpromoted), as one line
    ``PREFIX: WARNING: ...`` on stderr."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", LoudWarning)
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None) -> None:
            if issubclass(category, LoudWarning):
                print(f"{prefix}: WARNING: {message}", file=sys.stderr, flush=True)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield
