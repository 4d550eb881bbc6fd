"""Seeds of ``train_policy`` one after the other vs as Ray tasks, side by side in one run: ``reinvbc train-policy``
on this checkout's ``data/decoded`` and ``data/dynamics`` with ``params.yaml``'s policy section and ``--seeds`` /
``--iterations`` in place of its own (one torch thread a seed), here and with ``--ray`` on a cluster of ``--nodes``
one-CPU nodes started on this machine (``pipeline/localray.py``, root); each in a store of its own. Checks the two
policy folders are byte for byte the same, prints the wall times and, on paper, what 100 nodes would give.
Usage: ``python bench/ray_seeds.py [--seeds 1 2] [--iterations 500] [--nodes 2]``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.ray_decode import timed, tree  # noqa: E402
from pipeline.localray import LocalCluster  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--iterations", type=int, default=500)
    ap.add_argument("--nodes", type=int, default=2)
    a = ap.parse_args()
    reinvbc = str(Path(sys.executable).with_name("reinvbc"))
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["policy"].update(seeds=a.seeds, iterations=a.iterations, eval_every=max(1, a.iterations // 2), threads=1,
                            device="cpu")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "params.yaml").write_text(yaml.safe_dump(params))
        cmd = [reinvbc, "train-policy", "--params", str(tmp / "params.yaml"), "--decoded", str(ROOT / "data/decoded"),
               "--dynamics", str(ROOT / "data/dynamics")]
        env = {"REINVBC_HOME": str(tmp / "store_here"), "PATH": str(Path(sys.executable).parent)}
        t_series = timed([*cmd, "--out", str(tmp / "here"), "--metrics", str(tmp / "here.json")], {**os.environ, **env})
        with LocalCluster(tmp / "cluster", nodes=a.nodes, cpus=1) as c:
            t_ray = timed([*c.prefix, *cmd, "--out", str(tmp / "ray"), "--metrics", str(tmp / "ray.json"), "--ray",
                           c.address], {**c.env, "REINVBC_HOME": str(tmp / "store_ray")})
        here, there = tree(tmp / "here"), tree(tmp / "ray")
        same = here.keys() == there.keys() and all(here[k] == there[k] for k in here if not k.endswith(".png"))
        spans = {how: seed_spans(tmp / f"store_{how}") for how in ("here", "ray")}
    n = len(a.seeds)
    print(f"## train_policy seeds {a.seeds} ({a.iterations} iterations each), {platform.processor() or 'x86_64'}, "
          f"{time.strftime('%Y-%m-%d')}\n| how | wall s |\n|---|---|\n| one after the other | {t_series:.0f} |\n"
          f"| Ray, {a.nodes} nodes x 1 CPU | {t_ray:.0f} |\n\nspeed-up {t_series / t_ray:.2f}; the same policy "
          f"folder byte for byte (figures aside): {same}")
    for how, (seeds, stage) in spans.items():
        print(f"{how}: the stage's run {stage:.0f} s; each seed's run " + ", ".join(f"{d:.0f} s" for d in seeds))
    # a seed's own time here is the cost that fans out; the rest of the stage (loading, the baselines' checks,
    # the final checks and the registration) does not
    per_seed = sum(spans["here"][0]) / n
    fixed = spans["here"][1] - sum(spans["here"][0])
    ray_seed = max(spans["ray"][0])  # a task's time on a worker: loading the inputs again, then training
    for seeds in (5, 100):
        waves = math.ceil(seeds / 100)
        print(f"on paper: {seeds} seeds on 100 nodes: {fixed:.0f} s of the stage + {waves} wave(s) of {ray_seed:.0f} s "
              f"= ~{fixed + waves * ray_seed:.0f} s (one after the other: {fixed + seeds * per_seed:.0f} s)")


def seed_spans(store: Path) -> tuple[list[float], float]:
    """The seconds each seed's MLflow run lasted, and the stage's run, in the embedded store ``store``."""
    import mlflow

    from pipeline import tracking

    tracking.configure(store)
    runs = mlflow.search_runs(experiment_names=[tracking.EXPERIMENT], output_format="list")
    span = [(r.info.end_time - r.info.start_time) / 1000 for r in runs]
    child = [d for r, d in zip(runs, span, strict=True) if "mlflow.parentRunId" in r.data.tags]
    parent = [d for r, d in zip(runs, span, strict=True) if "mlflow.parentRunId" not in r.data.tags]
    return child, max(parent)

if __name__ == "__main__":
    main()
