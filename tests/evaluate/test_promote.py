"""The promotion gate: safety first, then the score; it fails closed."""

import math

import pytest

from pipeline.evaluate.promote import Gates, decide, score

REQUIRED = ("high_adhesion_straight", "split_friction_straight")


def run(eff=0.9, dev=0.5, lock=False, lock_time=0.0):
    return {"stopping_efficiency": eff, "deviation_deg": dev, "lockup": lock, "lock_time_s": lock_time}


def good(eff=0.9):
    return {sc: [run(eff), run(eff)] for sc in REQUIRED}


def test_a_safe_policy_is_promoted_when_no_worse_than_the_champion():
    d = decide(good(0.9), REQUIRED, champion_score=0.9)
    assert d.promote and d.reasons == () and d.score == pytest.approx(0.9)
    assert decide(good(0.9), REQUIRED).promote  # no champion yet
    worse = decide(good(0.8), REQUIRED, champion_score=0.85)
    assert not worse.promote and "below the champion" in worse.reasons[0]


def test_a_gate_failure_blocks_promotion_whatever_the_score():
    cand = good(1.2)  # better than any champion
    cand["split_friction_straight"][1] = run(1.2, lock=True, lock_time=0.35)
    d = decide(cand, REQUIRED, champion_score=0.1)
    assert not d.promote and d.reasons == ("split_friction_straight: wheel lock-up in 1 of 2 runs (up to 0.35 s)",)
    cand = good(1.2)
    cand["high_adhesion_straight"][0] = run(1.2, dev=1.6)
    assert decide(cand, REQUIRED).reasons == ("high_adhesion_straight: deviation 1.60 deg > 1.5 deg",)
    assert decide(cand, REQUIRED, gates=Gates(max_deviation_deg=2.0)).promote


@pytest.mark.parametrize("broken", ["missing_scenario", "nan", "none", "missing_key", "empty", "nothing_required",
                                    "nan_champion"])
def test_it_fails_closed(broken):
    cand, required, champion = good(), REQUIRED, 0.5
    if broken == "missing_scenario":
        del cand["split_friction_straight"]
    elif broken == "nan":
        cand["high_adhesion_straight"][0]["deviation_deg"] = math.nan
    elif broken == "none":
        cand["high_adhesion_straight"][0]["lockup"] = None
    elif broken == "missing_key":
        del cand["high_adhesion_straight"][1]["stopping_efficiency"]
    elif broken == "empty":
        cand["high_adhesion_straight"] = []
    elif broken == "nothing_required":
        required = ()
    else:
        champion = math.nan
    d = decide(cand, required, champion_score=champion)
    assert not d.promote and d.reasons
    assert "do not promote" in d.summary()


def test_score_is_the_mean_of_per_scenario_means():
    cand = {"a": [run(0.8), run(1.0)], "b": [run(0.6)]}
    assert score(cand, ("a", "b")) == pytest.approx((0.9 + 0.6) / 2)
    assert math.isnan(score(cand, ("a", "c")))
