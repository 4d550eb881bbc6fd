"""Promotion against the real MLflow registry (sqlite in a temp dir): challenger always, champion only
through the gates and not below the current champion; one word for the state (tag ``promotion``: ``champion`` or
``challenger``, with ``promotion_reason``) on the version and in the decision."""

import mlflow
import pytest

from pipeline import tracking
from pipeline.config import EvaluateConfig
from pipeline.evaluate.suites import IN_DIST, OUT_OF_DIST, SuiteRun
from pipeline.evaluate.variants import TEST_TRACK_VARIANT
from pipeline.stages.evaluate import SCORE_TAG, promotion
from pipeline.stages.train_policy import REGISTERED_MODEL


def _suites(eff, lock=False, dev=0.3):
    run = {"stopping_efficiency": eff, "deviation_deg": dev, "lockup": lock, "lock_time_s": 0.4 if lock else 0.0}
    return {s.name: SuiteRun(s, TEST_TRACK_VARIANT, 2, {sc: {"policy": [dict(run), dict(run)]} for sc in s.scenarios},
                             {}) for s in (IN_DIST, OUT_OF_DIST)}


@pytest.fixture
def registry(mlflow_home):
    tracking.configure(mlflow_home)
    client = mlflow.MlflowClient()
    client.create_registered_model(REGISTERED_MODEL)

    def new_version():
        return client.create_model_version(REGISTERED_MODEL, source=str(mlflow_home)).version

    return client, new_version


def test_champion_only_through_the_gates_and_a_better_score(registry):
    client, new_version = registry
    cfg = EvaluateConfig()
    v1 = new_version()
    d1 = promotion(_suites(0.80), cfg, {"version": v1})
    assert d1["promoted"] and d1["champion_before"] is None
    assert client.get_model_version_by_alias(REGISTERED_MODEL, "champion").version == v1
    assert client.get_model_version(REGISTERED_MODEL, v1).tags[SCORE_TAG] == "0.800000"
    assert _state(client, v1) == ("champion", "passes every gate; OOD mean stopping efficiency 0.800, first champion")
    assert (d1["promotion"], d1["promotion_reason"]) == _state(client, v1)

    v2 = new_version()  # safe but worse: challenger only
    d2 = promotion(_suites(0.70), cfg, {"version": v2})
    assert not d2["promoted"] and "below the champion's 0.800" in d2["reasons"][0]
    assert client.get_model_version_by_alias(REGISTERED_MODEL, "challenger").version == v2
    assert client.get_model_version_by_alias(REGISTERED_MODEL, "champion").version == v1
    assert _state(client, v2) == ("challenger", d2["reasons"][0]) and d2["promotion"] == "challenger"

    v3 = new_version()  # much better score, but a lock-up: never promoted
    d3 = promotion(_suites(0.99, lock=True), cfg, {"version": v3})
    assert not d3["promoted"] and all("lock-up" in r for r in d3["reasons"])
    state, reason = _state(client, v3)
    assert state == "challenger" and reason.count("lock-up") == 3 and reason.endswith("(and 7 more: promotion.md)")

    v4 = new_version()  # deviation gate
    assert not promotion(_suites(0.99, dev=2.0), cfg, {"version": v4})["promoted"]
    v5 = new_version()
    d5 = promotion(_suites(0.85), cfg, {"version": v5})
    assert d5["promoted"] and d5["champion_before"] == int(v1)
    assert client.get_model_version_by_alias(REGISTERED_MODEL, "champion").version == v5
    assert _state(client, v5)[0] == "champion" and "not below champion version 1's" in _state(client, v5)[1]
    assert _state(client, v1) == ("challenger", "version 5 became champion (OOD mean stopping efficiency 0.850)")
    assert promotion(_suites(0.85), cfg, {"version": v5})["promoted"]  # re-evaluated, still safe: stays
    d6 = promotion(_suites(0.85, lock=True), cfg, {"version": v5})  # re-evaluated, now locks: loses champion
    assert not d6["promoted"] and d6["demoted"] and "(was champion, loses the title)" in d6["summary"]
    assert "champion" not in client.get_registered_model(REGISTERED_MODEL).aliases
    assert _state(client, v5)[0] == "challenger" and "lock-up" in _state(client, v5)[1]
    states = {v.tags.get("promotion") for v in client.search_model_versions(f"name = '{REGISTERED_MODEL}'")}
    assert states == {"challenger"}  # v1 replaced, v5 lost the title: every version a challenger, no other word


def _state(client, version) -> tuple[str, str]:
    """A version's ``promotion`` and ``promotion_reason`` tags."""
    tags = client.get_model_version(REGISTERED_MODEL, version).tags
    return tags.get("promotion"), tags.get("promotion_reason")
