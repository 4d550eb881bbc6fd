"""The train-policy verdict: the selected policy against abs per surface, lock-up, deviation, the bar, where the
rest is."""

from pipeline.policy.verdict import surfaces, verdict

CONTROLLERS = ("rule", "no_control", "abs", "policy")
SIM_KEYS = ("deviation_max", "lockup_share", "lock_time", "return", "objective", "score", "bar")
MODEL_KEYS = ("speed", "slip", "yaw", "total", "length")


def result(policy_d=(9.81234567, 27.1, 14.9), abs_d=(9.98, 26.7, 14.48), lockup=0.0, deviation=0.6234,
           iteration=240.0, version=3.0) -> dict[str, float]:
    """A flat result shaped as ``train_policy.run`` returns it (every controller, simulator and model keys)."""
    out: dict[str, float] = {}
    for c in CONTROLLERS:
        d = policy_d if c == "policy" else abs_d if c == "abs" else (12.0, 30.0, 16.0)
        out |= {f"{c}.sim.distance_{s}": v for s, v in zip(("high", "low", "split"), d, strict=True)}
        out |= {f"{c}.sim.{k}": 0.123456789 for k in SIM_KEYS}
        out[f"{c}.sim.lockup_share"] = lockup if c == "policy" else 0.5 if c == "no_control" else 0.0
        out[f"{c}.sim.deviation_max"] = deviation if c == "policy" else 0.41
        out |= {f"{c}.model.{k}": -1.23456789 for k in MODEL_KEYS}
    out |= {"policy.target.high": 1.0, "policy.target.met": 1.0, "policy.target.margin_high": 2.1,
            "policy.iteration": iteration, "policy.registered_version": version}
    return out


def test_the_verdict_is_short_rounded_and_names_where_the_rest_is():
    r = result()
    assert len(r) > 60  # what the command used to print, one float a line
    text = verdict(r, "data/policy", "metrics/policy.json")
    lines = text.splitlines()
    assert len(lines) <= 10
    high = next(ln for ln in lines if ln.split()[:1] == ["high"])
    assert high.split() == ["high", "9.81", "m", "9.98", "m", "0.983"]
    assert "1.029" in next(ln for ln in lines if ln.split()[:1] == ["split"])
    assert "lock-up" in text and "none" in text and "0.62 deg" in text and "0.41 deg" in text
    assert "holds" in text and "iteration 240" in text and "reinvbc-policy version 3" in text
    assert "data/policy/checks.md" in text and "metrics/policy.json" in text
    assert "9.8123" not in text and "0.1234" not in text  # rounded; the other keys left to the files


def test_the_verdict_says_why_the_bar_fails():
    text = verdict(result(policy_d=(9.8, 29.0, 14.9), lockup=0.5, deviation=2.0))
    bar = next(ln for ln in text.splitlines() if ln.startswith("ABS bar"))
    assert "fails" in bar and "low 1.086 x abs > 1.05" in bar and "lock-up in 50% of the runs" in bar
    assert "deviation 2.00 deg > 1.5" in bar and "split" not in bar


def test_the_columns_line_up_and_missing_numbers_read_n_a():
    lines = verdict(result()).splitlines()
    rows = [ln for ln in lines if ln.startswith("  ")]
    assert len({ln.index("m ") for ln in rows[1:4]}) == 1  # the policy column ends at the same place
    r = {k: v for k, v in result().items() if not k.startswith("abs.") and k != "policy.registered_version"}
    text = verdict(r)
    assert surfaces(r) == ["high", "low", "split"] and "n/a" in text and "version n/a" in text
