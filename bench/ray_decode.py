"""Many logs on Ray, side by side in one run: ``reinvbc decode`` of >= 500 logs in one process, in a local pool of
2 processes, and fanned out on a Ray cluster started on this machine (``pipeline/localray.py``: a head and
``--nodes - 1`` more nodes of one CPU each, ``ray start`` as on a real cluster); checks the three datasets are
byte for byte the same; prints the per-log cost and, on paper, what 100 nodes would give.

The logs are copies of a recorded campaign (default ``data/raw/paper36``, the paper's 36 runs: ``dvc repro
collect``) under new names, so every log costs what a real one does; ``--session-frames N``: copies of one longer
test-track session (stops back to back) of N frames instead. Each figure is the wall time of the whole
command (start-up and the dataset's manifest included); the cluster's own start is timed apart.
Usage: ``python bench/ray_decode.py [--logs 504] [--source data/raw/paper36] [--nodes 2]`` (root: the cluster
runs in a loopback-only network namespace).
"""

from __future__ import annotations

import argparse
import math
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.localray import LocalCluster  # noqa: E402

SIGNALS = ROOT / "data" / "dbc" / "signals.yaml"


def copies(source: Path, n: int, dst: Path) -> list[Path]:
    """``n`` logs in ``dst``: the logs of ``source`` (with their run sheets) copied under new names, in turn."""
    logs = sorted(source.glob("*.blf"))
    if not logs:
        raise SystemExit(f"{source}: no .blf logs (run `dvc repro collect` first, or pass --source)")
    dst.mkdir(parents=True)
    out = []
    for i in range(n):
        log = logs[i % len(logs)]
        new = dst / f"{log.stem}_c{i // len(logs):03d}.blf"
        shutil.copyfile(log, new)
        sheet = log.with_name(log.name + ".json")
        if sheet.is_file():
            shutil.copyfile(sheet, new.with_name(new.name + ".json"))
        out.append(new)
    return out


def timed(cmd: list[str], env: dict | None = None) -> float:
    """Seconds the command took; SystemExit with its output when it fails."""
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{res.stdout}\n{res.stderr}")
    return time.perf_counter() - t0


def tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=504)
    ap.add_argument("--source", type=Path, default=ROOT / "data" / "raw" / "paper36")
    ap.add_argument("--nodes", type=int, default=2, help="Ray nodes of one CPU each (default: %(default)s)")
    ap.add_argument("--session-frames", type=int, default=0, help="instead of --source, copies of one generated "
                    "test-track session of this many frames (stops back to back, bench/decode_throughput.py)")
    a = ap.parse_args()
    reinvbc = str(Path(sys.executable).with_name("reinvbc"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        camp = tmp / "campaign"
        source = a.source
        if a.session_frames:
            sys.path.insert(0, str(ROOT / "bench"))
            from decode_throughput import generate

            from pipeline.canbus.dbc import load_dbc
            from pipeline.canbus.signalmap import load_signal_map

            smap = load_signal_map(SIGNALS)
            source = tmp / f"session_{a.session_frames}"
            source.mkdir()
            generate(source / "session.blf", a.session_frames, load_dbc(smap.dbc_path), smap)
        logs = copies(source, a.logs, camp)
        size = sum(p.stat().st_size for p in logs)
        base = [reinvbc, "decode", str(camp), "--signals", str(SIGNALS), "--no-track"]
        small = 6
        t_small = timed([reinvbc, "decode", *map(str, logs[:small]), "--signals", str(SIGNALS), "--no-track",
                         "--out", str(tmp / "small"), "--workers", "1"])
        t1 = timed([*base, "--out", str(tmp / "one"), "--workers", "1"])
        t2 = timed([*base, "--out", str(tmp / "pool"), "--workers", "2"])
        t0 = time.perf_counter()
        with LocalCluster(tmp / "cluster", nodes=a.nodes, cpus=1) as cluster:
            start = time.perf_counter() - t0
            tr = timed([*cluster.prefix, *base, "--out", str(tmp / "ray"), "--ray", cluster.address], cluster.env)
        one, pool, ray = tree(tmp / "one"), tree(tmp / "pool"), tree(tmp / "ray")
        same = one == pool == ray
    cost = (t1 - t_small) / (a.logs - small)  # one more log, on one CPU
    fixed = t_small - small * cost  # the command's start and end, whatever the number of logs
    eff = a.logs * cost / (tr - fixed) / a.nodes  # Ray's decoding throughput per CPU against one process's
    machine = platform.processor() or platform.machine()
    print(f"## Decode of {a.logs} logs ({size / 1e6:.1f} MB, copies of {source.name}), {machine}, Python "
          f"{platform.python_version()}, {time.strftime('%Y-%m-%d')}")
    print("| how | wall s | logs/s | speed-up vs one process |\n|---|---|---|---|")
    for name, t in (("one process (--workers 1)", t1), ("local pool (--workers 2)", t2),
                    (f"Ray, {a.nodes} nodes x 1 CPU (--ray)", tr)):
        print(f"| {name} | {t:.1f} | {a.logs / t:.1f} | {t1 / t:.2f} |")
    print(f"\nthe three datasets byte for byte the same: {same} ({len(one)} files); the cluster's start: {start:.0f} s")
    print(f"one log on one CPU: {cost * 1000:.0f} ms; a command's fixed cost: {fixed:.1f} s; Ray's throughput per "
          f"CPU: {eff:.2f} of one process's")
    for per_node in (2, 16):
        for n in (500, 10_000):
            waves = math.ceil(n / (100 * per_node))
            print(f"on paper: {n} logs on 100 nodes x {per_node} CPUs: {waves} wave(s) of {cost / eff:.2f} s + "
                  f"{fixed:.0f} s fixed = ~{fixed + waves * cost / eff:.0f} s (one process: {fixed + n * cost:.0f} s)")

if __name__ == "__main__":
    main()
