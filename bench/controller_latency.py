"""Deployment figures: bundle size, policy inference latency per 20 ms cycle (TorchScript, ONNX, int8 ONNX),
how much int8 changes the decisions, and the onboard controller's end-to-end cycle latency (frames in ->
command out) over >= 10 000 cycles of software-in-the-loop braking.

Uses the policy of ``data/policy`` (bundled here, verified on recorded states from ``data/decoded``; falls back
to random states when there is no dataset). Goals (deployment issue): cycle p99 <= 2 ms, inference p99 <= 1 ms.
Usage: ``python bench/controller_latency.py [--cycles 10000] [--calls 10000]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.deploy.bundle import ONNX, OnnxRuntime, load_bundle, write_bundle
from pipeline.deploy.sil import run_sil
from pipeline.policy import checkpoint
from pipeline.sim.scenarios import CATALOGUE, IN_DISTRIBUTION, make_episode


def percentiles(xs: list[float]) -> str:
    a = np.asarray(xs) * 1e3
    return f"p50 {np.percentile(a, 50):.3f} ms, p99 {np.percentile(a, 99):.3f} ms, max {a.max():.3f} ms"


def states(h: int, n: int) -> np.ndarray:
    if Path("data/decoded/manifest.parquet").is_file():
        from pipeline.deploy.pull import recorded_states

        return recorded_states("data/decoded", h, n)
    pol = checkpoint.load("data/policy")
    rng = np.random.default_rng(0)
    return (rng.normal(size=(n, h, 18)) * pol.obs_std.numpy() + pol.obs_mean.numpy()).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=10_000)
    ap.add_argument("--calls", type=int, default=10_000)
    a = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"{time.strftime('%Y-%m-%d')}")
    policy = checkpoint.load("data/policy")
    recorded = states(policy.h, 4096)
    with tempfile.TemporaryDirectory() as tmp:
        bundle = Path(tmp) / "bundle"
        manifest = write_bundle(policy, bundle, recorded, Path("data/dbc/reinvbc_testcar.dbc"),
                                Path("data/dbc/signals.yaml"), {"bench": True})
        size = sum(p.stat().st_size for p in bundle.iterdir())
        print(f"parameters {manifest['parameters']}, bundle {size / 1e6:.2f} MB "
              f"(policy.onnx {(bundle / ONNX).stat().st_size / 1e6:.2f} MB, policy.ts "
              f"{(bundle / 'policy.ts').stat().st_size / 1e6:.2f} MB)")
        from onnxruntime.quantization import QuantType, quantize_dynamic

        int8 = Path(tmp) / "policy.int8.onnx"
        quantize_dynamic(str(bundle / ONNX), str(int8), weight_type=QuantType.QInt8)
        print(f"int8 ONNX {int8.stat().st_size / 1e6:.2f} MB")
        runtimes = {"torchscript": load_bundle(bundle, "torchscript")[1], "onnx": load_bundle(bundle, "onnx")[1],
                    "onnx-int8": OnnxRuntime(int8)}
        ref = policy.act(recorded)
        one = recorded[:1]
        print(f"\npolicy inference, batch 1 (one 20 ms cycle), {a.calls} calls, 1 thread:")
        for name, rt in runtimes.items():
            for _ in range(200):
                rt.logits(one)
            lat = []
            for k in range(a.calls):
                w = recorded[k % len(recorded)][None]
                t0 = time.perf_counter()
                rt.logits(w)
                lat.append(time.perf_counter() - t0)
            agree = np.mean(np.all(rt.act(recorded) == ref, axis=1))
            print(f"  {name:12s} {percentiles(lat)}; decisions equal to torch on {agree:.2%} of "
                  f"{len(recorded)} recorded states")
        print(f"\nonboard controller cycle (decode frames -> window -> policy -> command frame sent), SIL stepped, "
              f">= {a.cycles} cycles:")
        specs = [make_episode(sc, None if k % 2 else 40.0, seed=k) for k in range(1000)
                 for sc in (IN_DISTRIBUTION if k % 2 == 0 else tuple(CATALOGUE))]
        for runtime in ("onnx", "torchscript"):
            lat, n, runs = [], 0, 0
            while n < a.cycles:
                res = run_sil(bundle, specs[runs % len(specs)], runtime=runtime, keep_latency=True,
                              unverified=True)  # a bundle written here, not pulled from the registry
                lat += res["latency"]
                n += len(res["latency"])
                runs += 1
            print(f"  {runtime:12s} {percentiles(lat)} over {n} cycles ({runs} stops)")


if __name__ == "__main__":
    main()
