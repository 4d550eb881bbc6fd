"""Decode throughput on a large generated log (>= 2 M frames), side by side in one run:

1. python-can bare read (iterate the log, nothing else) — the floor;
2. cantools per-frame ``decode_message`` loop over the mapped messages;
3. the project's vectorised decode of the same frames;
4. the project's end-to-end log -> quality gate -> 50 Hz grid -> Parquet episodes.

Goals (decode issue): (2)/(3) >= 20 and (4)/(1) <= 1.25. Also many logs decoded on 1 vs all cores.
Usage: ``python bench/decode_throughput.py [--frames 2000000] [--format blf]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from pipeline.canbus.build import build_dataset
from pipeline.canbus.dbc import load_dbc
from pipeline.canbus.encode import encode_run
from pipeline.canbus.logs import write_log
from pipeline.canbus.reader import read_frames
from pipeline.canbus.signalmap import load_signal_map
from pipeline.canbus.vdecode import MessageDecoder
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode

SIGNALS = Path(__file__).resolve().parents[1] / "data" / "dbc" / "signals.yaml"


def generate(path: Path, n_frames: int, db, smap) -> int:
    """A long test-track session: simulated stops back to back (1 s apart) until ``n_frames``."""
    names = ["high_adhesion_straight", "low_adhesion_straight", "split_friction_straight"]
    tr = run_episodes([make_episode(n, 40.0, seed=i) for i, n in enumerate(names)], make_controller("abs"))
    runs = [encode_run(db, smap, tr.frames[i], tr.commands[i], int(tr.n_frames[i])) for i in range(3)]

    def stream():
        t, n, i = 1.7e9, 0, 0
        while n < n_frames:
            run = runs[i % 3]
            for m in run:
                yield can.Message(timestamp=t + m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False,
                                  data=m.data, channel=0)
            t += run[-1].timestamp + 1.0
            n += len(run)
            i += 1

    count = 0

    def counted():
        nonlocal count
        for m in stream():
            count += 1
            yield m

    write_log(path, counted())
    return count


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=2_000_000)
    ap.add_argument("--format", default="blf", choices=["blf", "asc", "log"])
    ap.add_argument("--cantools-frames", type=int, default=200_000, help="frames timed in the cantools loop")
    a = ap.parse_args()
    smap = load_signal_map(SIGNALS)
    db = load_dbc(smap.dbc_path)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / f"session.{a.format}"
        t_gen, n = timed(lambda: generate(log, a.frames, db, smap))
        print(f"generated {n:,} frames ({log.stat().st_size / 1e6:.1f} MB {a.format}) in {t_gen:.1f} s")

        t_bare, _ = timed(lambda: sum(1 for _ in can.LogReader(str(log))))
        t_read_pc, _ = timed(lambda: read_frames(log, fast=False))
        t_read, (frames, _) = timed(lambda: read_frames(log))

        mapped = {db.get_message_by_name(m).frame_id: db.get_message_by_name(m) for m in smap.messages()}
        sel = np.flatnonzero(np.isin(frames.key, list(mapped)))[: a.cantools_frames]
        pairs = [(int(frames.key[i]), bytes(frames.data[i, : frames.length[i]])) for i in sel]
        t_ct, _ = timed(lambda: [db.decode_message(k, d, decode_choices=False) for k, d in pairs])
        n_mapped = int(np.isin(frames.key, list(mapped)).sum())
        t_ct_full = t_ct / len(pairs) * n_mapped

        def vectorised():
            for fid, msg in mapped.items():
                rows = frames.key == fid
                MessageDecoder(msg).decode(frames.data[rows, : msg.length])

        t_vec, _ = timed(vectorised)
        t_e2e, res = timed(lambda: build_dataset([log], Path(tmp) / "out", SIGNALS, workers=1, progress=False))

        print(f"\n{'':48s} {'seconds':>9s} {'frames/s':>12s}")
        rows = [("python-can bare read", t_bare, n),
                ("frame arrays through python-can's reader", t_read_pc, n),
                ("frame arrays, project reader" + (" (compiled BLF)" if a.format == "blf" else " (= python-can)"),
                 t_read, n),
                (f"cantools decode_message loop (timed {len(pairs):,})", t_ct_full, n_mapped),
                ("vectorised decode (same frames)", t_vec, n_mapped),
                ("end-to-end log -> Parquet episodes", t_e2e, n)]
        for name, t, k in rows:
            print(f"{name:48s} {t:9.2f} {k / t:12,.0f}")
        print(f"\ndecode speed-up vs cantools loop: {t_ct_full / t_vec:6.1f}x   (goal >= 20x)")
        print(f"end-to-end / bare read:           {t_e2e / t_bare:6.2f}    (goal <= 1.25)")
        print(f"episodes written: {res.counts()['episodes']}, status: {res.reports[0]['status']}")

        # many logs across cores
        logs = []
        for i in range(8):
            p = Path(tmp) / f"many_{i}.{a.format}"
            generate(p, max(a.frames // 40, 20_000), db, smap)
            logs.append(p)
        t1, _ = timed(lambda: build_dataset(logs, Path(tmp) / "m1", SIGNALS, workers=1, progress=False))
        tn, _ = timed(lambda: build_dataset(logs, Path(tmp) / "mn", SIGNALS, workers=os.cpu_count() or 1,
                                            progress=False))
        print(f"\n8 logs: 1 worker {t1:.2f} s, {os.cpu_count()} workers {tn:.2f} s ({t1 / tn:.2f}x)")


if __name__ == "__main__":
    main()
