"""Result tables like the paper's: one row per scenario, controllers side by side (mean +- std over
repetitions, best in bold), the paper's own figures in extra columns labelled as such; markdown and CSV.
"""

from __future__ import annotations

import csv
import io
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

PAPER_SOURCES = {"hil_out": "paper CarSim HIL", "real_out": "paper real car"}


@dataclass(frozen=True)
class Cell:
    """One controller in one scenario, over its repetitions."""

    distance_m: float
    distance_std: float
    deviation_deg: float
    deviation_std: float
    lockup: bool  #: in any repetition
    lock_time_s: float  #: mean over repetitions
    efficiency: float  #: mean stopping efficiency
    n: int


def summarise(reps: Sequence[Mapping[str, float]]) -> Cell:
    """Mean and std (0 for one run) of per-run metrics (``BrakingMetrics.as_dict()`` keys)."""
    if not reps:
        raise ValueError("no runs to summarise")

    def ms(key: str) -> tuple[float, float]:
        xs = [float(r[key]) for r in reps]
        return statistics.fmean(xs), statistics.stdev(xs) if len(xs) > 1 else 0.0

    d, ds = ms("distance_m")
    v, vs = ms("deviation_deg")
    return Cell(d, ds, v, vs, any(bool(r["lockup"]) for r in reps), ms("lock_time_s")[0],
                ms("stopping_efficiency")[0], len(reps))


def read_paper(path: str | Path) -> dict[tuple[str, str, str], dict[str, str]]:
    """The paper's table figures keyed by ``(table, scenario, controller)``; ``#`` lines are comments."""
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return {(r["table"], r["scenario"], r["controller"]): r for r in csv.DictReader(lines)}


def _paper_cell(row: Mapping[str, str] | None) -> str:
    if row is None:
        return "—"
    lt = "<" if row.get("note") == "lt" else ""
    std = f" ± {row['distance_std']}" if row.get("distance_std") else ""
    return f"{row['distance_m']}{std} m, {lt}{row['deviation_deg']}°"


def _bold_min(values: Sequence[float]) -> list[bool]:
    finite = [v for v in values if math.isfinite(v)]
    best = min(finite) if finite else math.nan
    return [math.isfinite(v) and v == best for v in values]


def markdown(cells: Mapping[str, Mapping[str, Cell]], controllers: Sequence[str],
             speeds: Mapping[str, float], paper: Mapping[tuple[str, str, str], Mapping[str, str]] | None = None,
             paper_controllers: Sequence[str] = ("reinvbc", "abs", "no_control")) -> str:
    """The paper-layout table: per scenario, each controller's distance (m) and deviation (deg) as mean ± std,
    lock-up (total time, s) and efficiency; the smallest distance and deviation in bold; then the paper's
    figures for the same scenario, in columns marked as the paper's."""
    head = ["scenario", "km/h"]
    for c in controllers:
        head += [f"{c} distance (m)", f"{c} deviation (°)", f"{c} lock-up (s)", f"{c} efficiency"]
    sources = [(t, pc) for t in PAPER_SOURCES for pc in paper_controllers
               if paper and any(k[0] == t and k[2] == pc for k in paper)]
    head += [f"{PAPER_SOURCES[t]}: {pc}" for t, pc in sources]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for sc, row in cells.items():
        present = [c for c in controllers if c in row]
        bold_d = dict(zip(present, _bold_min([row[c].distance_m for c in present]), strict=True))
        bold_v = dict(zip(present, _bold_min([row[c].deviation_deg for c in present]), strict=True))
        vals = [sc, f"{speeds.get(sc, math.nan):g}"]
        for c in controllers:
            if c not in row:
                vals += ["—"] * 4
                continue
            x = row[c]
            d = f"{x.distance_m:.1f} ± {x.distance_std:.1f}"
            v = f"{x.deviation_deg:.2f} ± {x.deviation_std:.2f}"
            vals += [f"**{d}**" if bold_d[c] else d, f"**{v}**" if bold_v[c] else v,
                     f"yes ({x.lock_time_s:.2f})" if x.lockup else "no", f"{x.efficiency:.2f}"]
        vals += [_paper_cell((paper or {}).get((t, sc, pc))) for t, pc in sources]
        out.append("| " + " | ".join(vals) + " |")
    return "\n".join(out) + "\n"


CSV_FIELDS = ("scenario", "speed_kmh", "controller", "source", "distance_m", "distance_std", "deviation_deg",
              "deviation_std", "lockup", "lock_time_s", "efficiency", "n")


def csv_text(cells: Mapping[str, Mapping[str, Cell]], speeds: Mapping[str, float],
             paper: Mapping[tuple[str, str, str], Mapping[str, str]] | None = None) -> str:
    """Long-format CSV: our cells (``source = ours``) and the paper's rows for the same scenarios."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    rows: Iterable[dict] = (
        {"scenario": sc, "speed_kmh": speeds.get(sc, ""), "controller": c, "source": "ours",
         "distance_m": f"{x.distance_m:.3f}", "distance_std": f"{x.distance_std:.3f}",
         "deviation_deg": f"{x.deviation_deg:.3f}", "deviation_std": f"{x.deviation_std:.3f}",
         "lockup": int(x.lockup), "lock_time_s": f"{x.lock_time_s:.3f}", "efficiency": f"{x.efficiency:.4f}",
         "n": x.n}
        for sc, row in cells.items() for c, x in row.items())
    w.writerows(rows)
    for (table, sc, c), r in sorted((paper or {}).items()):
        if sc in cells:
            w.writerow({"scenario": sc, "speed_kmh": r["speed_kmh"], "controller": c, "source": table,
                        "distance_m": r["distance_m"], "distance_std": r["distance_std"],
                        "deviation_deg": r["deviation_deg"], "deviation_std": r["deviation_std"]})
    return buf.getvalue()
