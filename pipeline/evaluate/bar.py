"""The ABS bar (policy-quality issues): what a braking policy must do against the production-style ``abs``.

In distribution (the three 40 km/h straights) every run of the policy locks no wheel (the contract's
definition), deviates at most ``max_deviation_deg``, and its mean distance per surface is at most
``distance_ratio`` x ``abs``'s; out of distribution (the paper's seven scenarios) every run locks nothing and
deviates at most ``max_deviation_deg``, and the mean distance is within ``distance_ratio`` x ``abs``'s in at least
``ood_within`` scenarios. ``abs`` itself fails that out-of-distribution safety part in 5 of the 7 scenarios on
this car (``bench/RESULTS.md``: every valve-code controller locks on the high-to-low friction jump, and ``abs``
deviates 1.7-2.8 deg on four of them), so the verdict also gives the proposed replacement,
``out_of_distribution_vs_ref``: no more runs with a lock-up than the reference has, and a worst deviation of at most
``max(max_deviation_deg, the reference's)`` per scenario. Computed from a suite's per-run metrics
(``suites.run_suite``), so the same numbers feed the bench, the evaluation stage and the promotion gate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

Runs = Mapping[str, Mapping[str, Sequence[Mapping[str, float]]]]  #: scenario -> controller -> per-run metrics


@dataclass(frozen=True)
class Bar:
    max_deviation_deg: float = 1.5
    distance_ratio: float = 1.05
    ood_within: int = 5  #: of the out-of-distribution scenarios, how many must be within the distance ratio

    def rows(self, runs: Runs, policy: str = "policy", ref: str = "abs") -> list[dict]:
        """Per scenario: the policy's and the reference's mean distance (m), their ratio, the policy's worst
        deviation (deg) and lock-up count, and whether each part of the bar holds."""
        out = []
        for sc, by in runs.items():
            d = float(np.mean([m["distance_m"] for m in by[policy]]))
            d_ref = float(np.mean([m["distance_m"] for m in by[ref]]))
            dev = max(m["deviation_deg"] for m in by[policy])
            dev_ref = max(m["deviation_deg"] for m in by[ref])
            locks = sum(bool(m["lockup"]) for m in by[policy])
            locks_ref = sum(bool(m["lockup"]) for m in by[ref])
            out.append({"scenario": sc, "distance_m": d, "ref_distance_m": d_ref, "ratio": d / d_ref,
                        "deviation_max_deg": dev, "lockups": locks, "runs": len(by[policy]),
                        "ref_deviation_max_deg": dev_ref, "ref_lockups": locks_ref,
                        "within": d <= self.distance_ratio * d_ref,
                        "safe": locks == 0 and dev <= self.max_deviation_deg,
                        "safe_vs_ref": locks <= locks_ref and dev <= max(self.max_deviation_deg, dev_ref)})
        return out

    def verdict(self, in_dist: Runs, ood: Runs | None = None, policy: str = "policy", ref: str = "abs") -> dict:
        """``{"in_distribution": bool, "out_of_distribution": bool | None, "out_of_distribution_vs_ref": bool |
        None, "met": bool, "stretch": bool}``: stretch = shorter than ``ref`` on every in-distribution surface (and
        safe); ``met`` uses the bar as written (``out_of_distribution``)."""
        rin = self.rows(in_dist, policy, ref)
        ok_in = all(r["within"] and r["safe"] for r in rin)
        ok_ood = ok_rel = None
        if ood is not None:
            rood = self.rows(ood, policy, ref)
            enough = sum(r["within"] for r in rood) >= self.ood_within
            ok_ood = all(r["safe"] for r in rood) and enough
            ok_rel = all(r["safe_vs_ref"] for r in rood) and enough
        return {"in_distribution": ok_in, "out_of_distribution": ok_ood, "out_of_distribution_vs_ref": ok_rel,
                "met": ok_in and ok_ood is not False,
                "stretch": ok_in and all(r["distance_m"] < r["ref_distance_m"] for r in rin)}


def markdown(runs: Runs, controllers: Sequence[str], bar: Bar = Bar(), policy: str = "policy",
             ref: str = "abs") -> str:
    """One table: per scenario, each controller's mean distance (m), worst deviation (deg) and lock-ups, and
    whether ``policy`` meets the bar there."""
    rows = {r["scenario"]: r for r in bar.rows(runs, policy, ref)}
    head = "| scenario | " + " | ".join(controllers) + f" | {policy} / {ref} | bar |"
    lines = [head, "|---|" + "---|" * (len(controllers) + 2)]
    for sc, by in runs.items():
        cells = []
        for c in controllers:
            ms = by[c]
            d = [m["distance_m"] for m in ms]
            se = np.std(d, ddof=1) / np.sqrt(len(d)) if len(d) > 1 else 0.0
            cells.append(f"{np.mean(d):.2f} ± {se:.2f} m, {max(m['deviation_deg'] for m in ms):.1f}°, "
                         f"lock {sum(bool(m['lockup']) for m in ms)}/{len(ms)}")
        r = rows[sc]
        ok = ("within" if r["within"] else "longer") + (", safe" if r["safe"] else ", UNSAFE")
        lines.append(f"| {sc} | " + " | ".join(cells) + f" | {r['ratio']:.3f} | {ok} |")
    return "\n".join(lines)
