"""The reality gap, as in the paper's Table ``sim_real_diff``: the same policy on the same scenarios on the HIL
rig and on the test track, braking distance (m) and deviation (deg) on each and the gap (track - rig), with the
paper's own CarSim-HIL and real-car figures beside ours.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from pipeline.evaluate.suites import SuiteRun
from pipeline.evaluate.tables import summarise

GAP_FIELDS = ("distance_rig_m", "distance_track_m", "distance_gap_m", "deviation_rig_deg", "deviation_track_deg",
              "deviation_gap_deg", "lockup_rig", "lockup_track")


def platform_gap(rig: SuiteRun, track: SuiteRun, controller: str = "policy") -> dict[str, dict[str, float]]:
    """Per scenario: ``controller``'s mean distance and deviation on the rig and on the track, and the gaps."""
    if rig.suite.scenarios != track.suite.scenarios:
        raise ValueError("the rig and the track must run the same scenarios")
    out = {}
    for sc in rig.suite.scenarios:
        a, b = summarise(rig.results[sc][controller]), summarise(track.results[sc][controller])
        out[sc] = {"speed_kmh": rig.suite.speed(sc),
                   "distance_rig_m": a.distance_m, "distance_track_m": b.distance_m,
                   "distance_gap_m": b.distance_m - a.distance_m,
                   "deviation_rig_deg": a.deviation_deg, "deviation_track_deg": b.deviation_deg,
                   "deviation_gap_deg": b.deviation_deg - a.deviation_deg,
                   "lockup_rig": float(a.lockup), "lockup_track": float(b.lockup)}
    return out


def _paper(paper: Mapping[tuple[str, str, str], Mapping[str, str]], sc: str) -> list[str]:
    sim, real = paper.get(("hil_out", sc, "reinvbc")), paper.get(("real_out", sc, "reinvbc"))
    if not (sim and real):
        return ["—"] * 4
    f = lambda r, k: float(r[k])  # noqa: E731
    return [f"{f(sim, 'distance_m'):.1f} / {f(real, 'distance_m'):.1f}",
            f"{f(real, 'distance_m') - f(sim, 'distance_m'):+.1f}",
            f"{f(sim, 'deviation_deg'):.1f} / {f(real, 'deviation_deg'):.1f}",
            f"{f(real, 'deviation_deg') - f(sim, 'deviation_deg'):+.1f}"]


def gap_markdown(gap: Mapping[str, Mapping[str, float]],
                 paper: Mapping[tuple[str, str, str], Mapping[str, str]] | None = None) -> str:
    """The gap table: ours (rig, track, gap) then the paper's (CarSim HIL / real car, gap) per scenario."""
    head = ["scenario", "km/h", "distance rig (m)", "distance track (m)", "gap (m)", "deviation rig (°)",
            "deviation track (°)", "gap (°)", "lock-up rig / track",
            "paper distance HIL / real (m)", "paper gap (m)", "paper deviation HIL / real (°)", "paper gap (°)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    yn = lambda x: "yes" if x else "no"  # noqa: E731
    for sc, g in gap.items():
        vals = [sc, f"{g['speed_kmh']:g}", f"{g['distance_rig_m']:.1f}", f"{g['distance_track_m']:.1f}",
                f"{g['distance_gap_m']:+.1f}", f"{g['deviation_rig_deg']:.2f}", f"{g['deviation_track_deg']:.2f}",
                f"{g['deviation_gap_deg']:+.2f}", f"{yn(g['lockup_rig'])} / {yn(g['lockup_track'])}",
                *_paper(paper or {}, sc)]
        out.append("| " + " | ".join(vals) + " |")
    mean_abs = lambda k: math.fsum(abs(g[k]) for g in gap.values()) / max(len(gap), 1)  # noqa: E731
    out.append(f"\nMean |gap|: distance {mean_abs('distance_gap_m'):.2f} m, deviation "
               f"{mean_abs('deviation_gap_deg'):.2f}°.")
    return "\n".join(out) + "\n"
