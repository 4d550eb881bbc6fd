"""What ``reinvbc pull`` may take from the MLflow registry: a version by alias or number, and whether it passed
promotion.

The evaluate stage tags each version it evaluates ``promotion`` (``champion`` when it passed the gates and the
score, else ``challenger``; versions evaluated before that wrote ``rejected``) and ``promotion_reason`` (why).
Only a version tagged ``champion`` is pulled unless the user forces it: anything else — not promoted, or never
evaluated (no tag) — is refused with that reason, and a forced pull warns with it. When an alias or a version is
missing, the error lists what the registry does hold: each alias with its version, each version with its tag.
"""

from __future__ import annotations

import warnings

import mlflow

from pipeline.deploy.anchor import LoudWarning
from pipeline.stages.registry import CHAMPION as PROMOTED  # the tag of a version that passed promotion
from pipeline.stages.registry import PROMOTION_TAG, REASON_TAG

LISTED = 12  #: newest versions named in an error (older ones counted)


class NotPromotedWarning(LoudWarning):
    """A version pulled although it did not pass promotion (``--force``)."""


def promotion(mv) -> tuple[str, str]:
    """``(tag, reason)`` of a model version: its ``promotion`` tag (``"never evaluated"`` when it has none) and its
    ``promotion_reason`` (``""`` when none)."""
    return mv.tags.get(PROMOTION_TAG) or "never evaluated", mv.tags.get(REASON_TAG, "")


def listing(name: str, client: mlflow.MlflowClient | None = None) -> str:
    """What the registry holds of ``name``, in one line: ``NAME has aliases champion -> 3, challenger -> 4;
    versions 4 (challenger), 3 (champion), 2 (never evaluated)`` (the newest ``LISTED`` versions)."""
    client = client or mlflow.MlflowClient()
    try:
        aliases = client.get_registered_model(name).aliases
    except mlflow.exceptions.MlflowException:
        return f"no model {name} is registered (train one: `dvc repro`, or `reinvbc train-policy`)"
    versions = sorted(client.search_model_versions(f"name = '{name}'"), key=lambda v: -int(v.version))
    named = ("aliases " + ", ".join(f"{a} -> {v}" for a, v in sorted(aliases.items()))) if aliases else "no alias"
    shown = ", ".join(f"{v.version} ({promotion(v)[0]})" for v in versions[:LISTED]) or "none"
    older = f" and {len(versions) - LISTED} older" if len(versions) > LISTED else ""
    return f"{name} has {named}; versions {shown}{older}"


def resolve(name: str, alias: str | None = None, version: int | None = None):
    """The registry's model version of ``name`` at ``alias`` or ``version``; when there is none, a ``ValueError``
    that lists the aliases and versions there are."""
    if (alias is None) == (version is None):
        raise ValueError("give exactly one of --alias and --version")
    client = mlflow.MlflowClient()
    try:
        return client.get_model_version_by_alias(name, alias) if alias else client.get_model_version(name,
                                                                                                      str(version))
    except mlflow.exceptions.MlflowException:
        what = f"alias {alias!r}" if alias else f"version {version}"
        why = ""
        if alias == PROMOTED:
            try:
                passed = [str(v.version) for v in client.search_model_versions(f"name = '{name}'")
                          if promotion(v)[0] == PROMOTED]
            except mlflow.exceptions.MlflowException:
                passed = []
            why = (f" (no version holds it now; promoted earlier: {', '.join(sorted(passed, key=int))})" if passed
                   else " (no version has passed promotion yet)")
        raise ValueError(f"the registry has no {name} {what}{why}; {listing(name, client)}. Pull one with "
                         "--alias NAME or --version N (and --force for a version not promoted)") from None


def check_promoted(mv, force: bool = False) -> str | None:
    """None for a version that passed promotion; otherwise refuse it (``ValueError``) unless ``force``, then warn
    (:class:`NotPromotedWarning`) and return why it is not promoted."""
    tag, reason = promotion(mv)
    if tag == PROMOTED:
        return None
    why = f"{mv.name} version {mv.version} is not promoted (promotion: {tag}{f': {reason}' if reason else ''})"
    if not force:
        raise ValueError(f"{why}; only a version that passed `reinvbc evaluate`'s promotion is pulled: pass --force "
                         "to pull it anyway")
    warnings.warn(f"{why}; pulled anyway (--force)", NotPromotedWarning, stacklevel=2)
    return why
