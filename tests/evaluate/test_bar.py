"""The ABS bar of the policy-quality issues, on hand-made per-run metrics."""

from pipeline.evaluate.bar import Bar, markdown


def _runs(policy_d, dev=0.5, lock=False, abs_d=10.0, n=5):
    run = lambda d, dv, lk: {"distance_m": d, "deviation_deg": dv, "lockup": lk}  # noqa: E731
    return {"policy": [run(policy_d, dev, lock)] * n, "abs": [run(abs_d, 0.2, False)] * n}


def test_in_distribution_needs_every_run_safe_and_every_surface_within_the_ratio():
    bar = Bar()
    ok = {"high": _runs(10.4), "low": _runs(9.0), "split": _runs(10.5)}
    assert bar.verdict(ok) == {"in_distribution": True, "out_of_distribution": None, "met": True, "stretch": False}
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
    assert bar.verdict(ind, four) == {"in_distribution": True, "out_of_distribution": False, "met": False,
                                      "stretch": False}
    unsafe = {**five, "s0": _runs(10.0, dev=2.0)}
    assert not bar.verdict(ind, unsafe)["met"]
    table = markdown(unsafe, ("policy", "abs"), bar)
    assert "| s0 | 10.00 ± 0.00 m, 2.0°, lock 0/5 | 10.00 ± 0.00 m, 0.2°, lock 0/5 | 1.000 | within, UNSAFE |" in table
    assert "| s6 |" in table and "longer, safe" in table
