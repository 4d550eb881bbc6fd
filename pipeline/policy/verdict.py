"""The short verdict ``reinvbc train-policy`` prints: the selected policy against ``abs`` on the simulator check.

Pure: the flat result of ``pipeline.stages.train_policy.run`` in (``<controller>.sim.distance_<surface>`` in m,
``<controller>.sim.lockup_share`` (share of the checked runs, 0..1), ``<controller>.sim.deviation_max`` (deg),
``policy.iteration``, ``policy.registered_version``), a few lines of text out. The bar it reads is the in-distribution
part of the ABS bar (:class:`pipeline.evaluate.bar.Bar`): per surface at most ``distance_ratio`` x ``abs``'s
distance, no lock-up, deviation at most ``max_deviation_deg``. Everything else stays in the files it names.
"""

from __future__ import annotations

from collections.abc import Mapping

from pipeline.evaluate.bar import Bar

BAR = Bar()  #: the ABS bar's default thresholds
PREFIX = "sim.distance_"  #: + surface: the check's mean stopping distance on that surface (m)


def _num(result: Mapping[str, float], key: str) -> float | None:
    """``result[key]`` as a float, None when absent or not a number."""
    v = result.get(key)
    return float(v) if isinstance(v, int | float) and v == v else None


def _fmt(x: float | None, spec: str, unit: str = "") -> str:
    return "n/a" if x is None else f"{x:{spec}}{unit}"


def surfaces(result: Mapping[str, float], controller: str = "policy") -> list[str]:
    """The surfaces the check scored ``controller`` on (``high``, ``low``, ``split``), in the result's order."""
    head = f"{controller}.{PREFIX}"
    return [k.removeprefix(head) for k in result if k.startswith(head)]


def verdict(result: Mapping[str, float], out: str = "data/policy", metrics: str = "metrics/policy.json",
            model: str = "reinvbc-policy", bar: Bar = BAR) -> str:
    """The verdict on ``result`` as text: one row per surface (policy and ``abs`` distance, m, and their ratio),
    lock-up and deviation against ``abs``, whether the in-distribution bar holds on the check and why not, the
    selected iteration, the version registered as ``model``, and where the full results are (``out``, ``metrics``)."""
    rows = [("surface", "policy", "abs", "policy/abs")]
    fails: list[str] = []
    for s in surfaces(result):
        d, ref = _num(result, f"policy.{PREFIX}{s}"), _num(result, f"abs.{PREFIX}{s}")
        ratio = d / ref if d is not None and ref else None
        if ratio is not None and ratio > bar.distance_ratio:
            fails.append(f"{s} {ratio:.3f} x abs > {bar.distance_ratio:g}")
        rows.append((s, _fmt(d, ".2f", " m"), _fmt(ref, ".2f", " m"), _fmt(ratio, ".3f")))
    lock, lock_ref = _num(result, "policy.sim.lockup_share"), _num(result, "abs.sim.lockup_share")
    dev, dev_ref = _num(result, "policy.sim.deviation_max"), _num(result, "abs.sim.deviation_max")
    if lock:
        fails.append(f"lock-up in {lock:.0%} of the runs")
    if dev is not None and dev > bar.max_deviation_deg:
        fails.append(f"deviation {dev:.2f} deg > {bar.max_deviation_deg:g}")

    def share(x: float | None) -> str:
        return "n/a" if x is None else ("none" if x == 0 else f"{x:.0%} of the runs")

    rows.append(("lock-up", share(lock), share(lock_ref), ""))
    rows.append(("deviation", _fmt(dev, ".2f", " deg"), _fmt(dev_ref, ".2f", " deg"), "(worst run)"))
    width = [max(len(r[i]) for r in rows) for i in range(4)]
    table = [f"  {r[0]:<{width[0]}}  {r[1]:>{width[1]}}  {r[2]:>{width[2]}}  {r[3]:>{width[3]}}".rstrip()
             for r in rows]
    it, version = _num(result, "policy.iteration"), _num(result, "policy.registered_version")
    verdict_line = ("holds" if not fails else "fails: " + "; ".join(fails)) if surfaces(result) else "n/a"
    return "\n".join([
        "the selected policy vs abs in the simulator check (mean stopping distance per surface):",
        *table,
        f"ABS bar on the check (<= {bar.distance_ratio:g} x abs, no lock-up, deviation <= "
        f"{bar.max_deviation_deg:g} deg): {verdict_line}",
        f"selected: iteration {_fmt(it, '.0f')}; registered as {model} version {_fmt(version, '.0f')}",
        f"full results: {out}/checks.md, {out}/learning_curves.png, {metrics}",
    ])
