"""The ABS bar of the policy-quality issues, on hand-made per-run metrics."""

from pipeline.evaluate.bar import Bar, markdown


def _runs(policy_d, dev=0.5, lock=False, abs_d=10.0, n=5, abs_dev=0.2, abs_lock=False):
    run = lambda d, dv, lk: {"distance_m": d, "deviation_deg": dv, "lockup": lk}  # noqa: E731
    return {"policy": [run(policy_d, dev, lock)] * n, "abs": [run(abs_d, abs_dev, abs_lock)] * n}


def test_in_distribution_needs_every_run_safe_and_every_surface_within_the_ratio():
    bar = Bar()
    ok = {"high": _runs(10.4), "low": _runs(9.0), "split": _runs(10.5)}
    assert bar.verdict(ok) == {"in_distribution": True, "out_of_distribution": None,
                               "out_of_distribution_vs_ref": None, "met": True, "stretch": False}
    assert bar.verdict({**ok, "high": _runs(9.9), "split": _runs(9.0)})["stretch"]
    assert not bar.verdict({**ok, "split": _runs(10.6)})["in_distribution"]  # 1.06 x abs
    assert not bar.verdict({**ok, "low": _runs(9.0, dev=1.6)})["in_distribution"]
    assert not bar.verdict({**ok, "low": _runs(9.0, lock=True)})["in_distribution"]


def test_out_of_distribution_needs_safety_everywhere_and_the_ratio_in_five_of_seven():
    bar = Bar()
    ind = {"high": _runs(10.0)}
    five = {f"s{i}": _runs(10.0 if i < 5 else 12.0) for i in range(7)}
    assert bar.verdict(ind, five)["out_of_distribution"] is True
    four = {f"s{i}": _runs(10.0 if i < 4 else 12.0) for i in range(7)}
    assert bar.verdict(ind, four) == {"in_distribution": True, "out_of_distribution": False,
                                      "out_of_distribution_vs_ref": False, "met": False, "stretch": False}
    unsafe = {**five, "s0": _runs(10.0, dev=2.0)}
    assert not bar.verdict(ind, unsafe)["met"]
    table = markdown(unsafe, ("policy", "abs"), bar)
    assert "| s0 | 10.00 ± 0.00 m, 2.0°, lock 0/5 | 10.00 ± 0.00 m, 0.2°, lock 0/5 | 1.000 | within, UNSAFE |" in table
    assert "| s6 |" in table and "longer, safe" in table


def test_the_proposed_out_of_distribution_part_forgives_what_the_reference_does_too():
    """Lock-up where abs locks as well, and deviation up to abs's own when that is above 1.5 deg (the bar as written
    is failed by abs itself in 5 of 7 scenarios on this car): what the proposed replacement forgives, and only that."""
    bar = Bar()
    ind = {"high": _runs(10.0)}
    five = {f"s{i}": _runs(10.0 if i < 5 else 12.0) for i in range(7)}
    both_lock = {**five, "s0": _runs(10.0, lock=True, abs_lock=True)}
    abs_drifts = {**five, "s1": _runs(10.0, dev=2.4, abs_dev=2.8)}
    for runs in (both_lock, abs_drifts):
        v = bar.verdict(ind, runs)
        assert v["out_of_distribution"] is False and v["out_of_distribution_vs_ref"] is True
    only_policy_locks = {**five, "s0": _runs(10.0, lock=True)}
    locks_more_often = {**five, "s0": {**_runs(10.0, lock=True), "abs": _runs(10.0)["abs"][:4]
                                       + [{"distance_m": 10.0, "deviation_deg": 0.2, "lockup": True}]}}
    drifts_more = {**five, "s1": _runs(10.0, dev=2.9, abs_dev=2.8)}
    for runs in (only_policy_locks, locks_more_often, drifts_more):
        assert bar.verdict(ind, runs)["out_of_distribution_vs_ref"] is False
