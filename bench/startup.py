"""CLI start-up, side by side in one run: wall time of the commands a user types first, and what they import.

Each command runs in a fresh subprocess (``PYTHONPATH`` = the tree measured, the same interpreter): wall time is
the median (and the minimum) of ``--repeat`` runs after one warm-up (byte-code and numba caches written), the
trees' runs interleaved so that a busy machine slows both alike; the cumulative import time of the heavy packages
comes from one more run under ``python -X importtime``. Commands: ``reinvbc --help``,
``reinvbc decode --help``, ``reinvbc report --help``, ``import pipeline.stages.decode``, and ``decode`` /
``report`` / ``report --plot`` of one simulated 40 km/h stop (a BLF log written once by the first tree).

Usage: ``python bench/startup.py [TREE ...] [--repeat 5]`` (default TREE: this checkout). To compare with an
older commit without touching the working tree: ``git worktree add /tmp/base <commit>`` and
``python bench/startup.py /tmp/base .``.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HEAVY = ("torch", "mlflow", "numba", "matplotlib", "pandas", "pyarrow")
ROOT = Path(__file__).resolve().parents[1]
_LINE = re.compile(r"import time:\s+\d+ \|\s+(\d+) \|\s*(\S+)")


def commands(log: Path, work: Path) -> list[tuple[str, list[str]]]:
    """(label, argv after the interpreter) of every measured command."""
    cli = [str(Path(sys.executable).with_name("reinvbc"))]
    return [
        ("reinvbc --help", [*cli, "--help"]),
        ("reinvbc decode --help", [*cli, "decode", "--help"]),
        ("reinvbc report --help", [*cli, "report", "--help"]),
        ("import pipeline.stages.decode", ["-c", "import pipeline.stages.decode"]),
        ("reinvbc decode LOG --no-track", [*cli, "decode", str(log), "--out", str(work / "decoded"), "--no-track"]),
        ("reinvbc report LOG", [*cli, "report", str(log)]),
        ("reinvbc report LOG --plot", [*cli, "report", str(log), "--plot", str(work / "stop.png")]),
    ]


def run(tree: Path, argv: list[str], importtime: bool = False) -> tuple[float, str]:
    """Wall time (s) of ``python [-X importtime] argv`` in ``tree``, and its stderr."""
    env = {**os.environ, "PYTHONPATH": str(tree), "MLFLOW_DISABLE_TELEMETRY": "true", "DO_NOT_TRACK": "1"}
    cmd = [sys.executable, *(["-X", "importtime"] if importtime else []), *argv]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(argv)} in {tree} failed ({p.returncode}): {p.stderr[-500:]}")
    return wall, p.stderr


def heavy_import_ms(stderr: str) -> dict[str, float]:
    """Cumulative import time (ms) of each heavy package that the run imported (its top-level line)."""
    out: dict[str, float] = {}
    for cum_us, name in _LINE.findall(stderr):
        if name in HEAVY:
            out[name] = out.get(name, 0.0) + int(cum_us) / 1000
    return out


def label(tree: Path) -> str:
    """The tree's commit, marked when it has uncommitted changes."""
    sha = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip() or "?"
    dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    return f"{sha}{'+changes' if dirty else ''}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trees", nargs="*", type=Path, default=[ROOT], help="checkouts to measure (default: this one)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per command (median; default 5)")
    a = ap.parse_args()
    trees = [t.resolve() for t in a.trees]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"wall: median (min) of {a.repeat} interleaved runs after a warm-up; imports: cumulative ms from "
          "-X importtime\n")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        log = work / "stop.blf"
        run(trees[0], [str(Path(sys.executable).with_name("reinvbc")), "simulate", "--scenario",
                       "high_adhesion_straight", "--speed", "40", "--controller", "abs", "--log", str(log)])
        names = [label(t) for t in trees]
        rows = []
        for name, argv in commands(log, work):
            walls: list[list[float]] = [[] for _ in trees]
            for tree in trees:
                run(tree, argv)
            for _ in range(a.repeat):
                for i, tree in enumerate(trees):
                    walls[i].append(run(tree, argv)[0])
            rows.append((name, [(statistics.median(w), min(w), heavy_import_ms(run(tree, argv, importtime=True)[1]))
                                for w, tree in zip(walls, trees, strict=True)]))
    width = max(len(n) for n, _ in rows) + 2
    print(f"{'wall time (s): median (min)':<{width}}" + "".join(f"{n:>20}" for n in names))
    for name, cells in rows:
        print(f"{name:<{width}}" + "".join(f"{f'{med:.2f} ({lo:.2f})':>20}" for med, lo, _ in cells))
    print(f"\n{'imports (ms)':<{width}}{'tree':<16}" + "".join(f"{h:>11}" for h in HEAVY))
    for name, cells in rows:
        for i, (_, _, imp) in enumerate(cells):
            print(f"{name if i == 0 else '':<{width}}{names[i]:<16}"
                  + "".join(f"{imp[h]:>11.0f}" if h in imp else f"{'-':>11}" for h in HEAVY))


if __name__ == "__main__":
    main()
