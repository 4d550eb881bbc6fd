"""The robustness sweep (beyond the paper): the policy and the ``abs`` baseline on the in-distribution tests
while one factor of the car changes (:data:`pipeline.evaluate.variants.ROBUSTNESS`) — distance and deviation
of each, the policy's distance relative to ``abs``, and lock-up.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping

from pipeline.evaluate.suites import SuiteRun
from pipeline.evaluate.tables import summarise

ROBUST_FIELDS = ("case", "variant", "scenario", "policy_distance_m", "abs_distance_m", "distance_ratio",
                 "policy_deviation_deg", "abs_deviation_deg", "policy_lockup", "abs_lockup")


def robustness_rows(runs: Mapping[str, SuiteRun], policy: str = "policy", baseline: str = "abs") -> list[dict]:
    """One row per variant x scenario (means over repetitions); ``distance_ratio`` = policy / baseline."""
    rows = []
    for name, run in runs.items():
        for sc in run.suite.scenarios:
            p, b = summarise(run.results[sc][policy]), summarise(run.results[sc][baseline])
            rows.append({"case": f"{name}/{sc}", "variant": name, "scenario": sc,
                         "policy_distance_m": p.distance_m, "abs_distance_m": b.distance_m,
                         "distance_ratio": p.distance_m / b.distance_m,
                         "policy_deviation_deg": p.deviation_deg, "abs_deviation_deg": b.deviation_deg,
                         "policy_lockup": float(p.lockup), "abs_lockup": float(b.lockup)})
    return rows


def robustness_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, ROBUST_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows)
    return buf.getvalue()


def robustness_markdown(rows: list[dict]) -> str:
    """Variant x scenario: policy and abs distance (m), their ratio, deviations (deg), lock-up."""
    head = ["variant", "scenario", "policy distance (m)", "abs distance (m)", "policy / abs",
            "policy deviation (°)", "abs deviation (°)", "lock-up policy / abs"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    yn = lambda x: "yes" if x else "no"  # noqa: E731
    for r in rows:
        out.append("| " + " | ".join([
            r["variant"], r["scenario"], f"{r['policy_distance_m']:.2f}", f"{r['abs_distance_m']:.2f}",
            f"{r['distance_ratio']:.2f}", f"{r['policy_deviation_deg']:.2f}", f"{r['abs_deviation_deg']:.2f}",
            f"{yn(r['policy_lockup'])} / {yn(r['abs_lockup'])}"]) + " |")
    return "\n".join(out) + "\n"
