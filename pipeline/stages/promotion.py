"""The promotion decision for an evaluated policy version, and its state in the MLflow registry.

One word for the promotion state everywhere: a version ``evaluate`` judged carries tag ``promotion`` =
``champion`` (it passed every gate and scored at least the champion before it) or ``challenger`` (anything else,
also a champion that a newer version replaced or that failed its re-evaluation), and ``promotion_reason`` (why, in
one line); the evaluate run carries the same two tags, ``promotion.json`` the same two keys. A version never
evaluated has neither (``reinvbc pull`` refuses what is not ``champion``, ``pipeline/deploy/registry.py``).
Aliases: ``challenger`` on the newest evaluated version, ``champion`` on the one that holds the title.
"""

from __future__ import annotations

import mlflow

from pipeline import tracking
from pipeline.evaluate.promote import Gates, decide
from pipeline.evaluate.suites import OUT_OF_DIST, SuiteRun
from pipeline.stages.registry import CHALLENGER, CHAMPION, PROMOTION_TAG, REASON_TAG, REGISTERED_MODEL

__all__ = ["CHALLENGER", "CHAMPION", "PROMOTION_TAG", "REASON_TAG", "apply_promotion", "decide_promotion",
           "promotion", "promotion_reason", "set_promotion"]
SCORE_TAG = "ood_mean_efficiency"
REASONS_SHOWN = 3  #: reasons written into ``promotion_reason`` (all of them: ``promotion.md``)


def decide_promotion(suites: dict[str, SuiteRun], cfg, reg: dict | None) -> dict:
    """The promotion decision (nothing is written): gate the evaluated version on every scenario of both suites,
    score it on the OOD suite against the current champion (:func:`pipeline.evaluate.promote.decide`)."""
    version = str(reg["version"]) if reg else "unregistered"
    candidate = {f"{name}/{sc}": row["policy"] for name, r in suites.items() for sc, row in r.results.items()}
    ood = [k for k in candidate if k.startswith(OUT_OF_DIST.name + "/")]
    champ = tracking.alias_version(REGISTERED_MODEL, CHAMPION)
    champ_score = float(champ.tags[SCORE_TAG]) if champ and SCORE_TAG in champ.tags else None
    if champ and str(champ.version) == version:
        champ_score = None  # re-evaluating the champion: the gates decide whether it stays
    d = decide(candidate, tuple(candidate), champ_score, Gates(cfg.max_deviation_deg), score_on=ood)
    before = f"version {champ.version} ({champ_score})" if champ else "none"
    demoted = bool(champ and str(champ.version) == version and not d.promote)
    summary = (f"reinvbc-policy version {version}: {CHAMPION if d.promote else CHALLENGER}"
               f"{' (was champion, loses the title)' if demoted else ''} — OOD mean stopping efficiency {d.score:.3f}; "
               f"champion before: {before}" + "".join(f"\n- {r}" for r in d.reasons))
    if not reg:
        summary = ("an unregistered policy folder: the gates and the score are computed, the registry is not touched"
                   f" — OOD mean stopping efficiency {d.score:.3f}" + "".join(f"\n- {r}" for r in d.reasons))
        return {"version": None, "promoted": False, "score": d.score, "demoted": False, "champion_before": None,
                "reasons": list(d.reasons), "summary": summary, "promotion": CHALLENGER,
                "promotion_reason": "an unregistered policy folder: the registry is not touched"}
    out = {"version": int(version), "promoted": d.promote, "score": d.score, "demoted": demoted,
           "champion_before": int(champ.version) if champ else None, "reasons": list(d.reasons), "summary": summary,
           "promotion": CHAMPION if d.promote else CHALLENGER}
    return out | {"promotion_reason": promotion_reason(out)}


def promotion(suites: dict[str, SuiteRun], cfg, reg: dict) -> dict:
    """Decide and apply at once (see :func:`decide_promotion`, :func:`apply_promotion`)."""
    decision = decide_promotion(suites, cfg, reg)
    apply_promotion(decision)
    return decision


def promotion_reason(decision: dict) -> str:
    """Why, in one line: the first :data:`REASONS_SHOWN` reasons not to promote, or what the champion beat."""
    if decision["promoted"]:
        before = decision.get("champion_before")
        return (f"passes every gate; OOD mean stopping efficiency {decision['score']:.3f}"
                + (f", not below champion version {before}'s" if before and before != decision["version"] else
                   (", re-evaluated champion" if before else ", first champion")))
    reasons = list(decision["reasons"])
    more = f" (and {len(reasons) - REASONS_SHOWN} more: promotion.md)" if len(reasons) > REASONS_SHOWN else ""
    return "; ".join(reasons[:REASONS_SHOWN]) + more


def set_promotion(client: mlflow.MlflowClient, version: str, state: str, reason: str) -> None:
    """Tag a version ``promotion = state`` (:data:`CHAMPION` or :data:`CHALLENGER`) and ``promotion_reason``."""
    client.set_model_version_tag(REGISTERED_MODEL, version, PROMOTION_TAG, state)
    client.set_model_version_tag(REGISTERED_MODEL, version, REASON_TAG, reason[:4000])


def apply_promotion(decision: dict) -> None:
    """Write a decision to the registry: alias ``challenger``, score and promotion tags, alias ``champion`` when
    promoted (the champion before becomes ``challenger``, with the reason); a champion that fails its
    re-evaluation loses the alias. Called after every output is written."""
    client = mlflow.MlflowClient()
    version = str(decision["version"])
    client.set_registered_model_alias(REGISTERED_MODEL, CHALLENGER, version)
    client.set_model_version_tag(REGISTERED_MODEL, version, SCORE_TAG, f"{decision['score']:.6f}")
    set_promotion(client, version, CHAMPION if decision["promoted"] else CHALLENGER, promotion_reason(decision))
    before = decision.get("champion_before")
    if decision["promoted"]:
        if before is not None and str(before) != version:
            set_promotion(client, str(before), CHALLENGER, f"version {version} became champion (OOD mean stopping "
                                                            f"efficiency {decision['score']:.3f})")
        client.set_registered_model_alias(REGISTERED_MODEL, CHAMPION, version)
    elif decision["demoted"]:
        client.delete_registered_model_alias(REGISTERED_MODEL, CHAMPION)
