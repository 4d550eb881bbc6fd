"""SAC in the learned model vs SAC in the simulator (the true dynamics), side by side, same loop and budget.

The model-based run is what the ``train_policy`` stage does; the simulator run is the reference it cannot beat:
the same ``train_policy`` loop with ``SimWindowEnv`` in place of ``ModelEnv``. Both check their policy on the
simulated car every window; the script prints both learning curves and the ratio of final simulator scores
(model-trained / simulator-trained; 1.0 = the model costs nothing). Uses ``params.yaml:policy`` (speed
augmentation off for the reference: the simulator can brake at any speed) and ``data/dynamics``.
Both runs mix ``recorded_share`` of each batch from the recorded braking steps, as the stage does.
Usage: ``python bench/sac_reference.py [--iterations 3000] [--eval-every 500] [--set recorded_share=0]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import torch
import yaml

from pipeline.config import load_params, policy_config
from pipeline.dynamics import checkpoint
from pipeline.dynamics.data import load_split
from pipeline.dynamics.env import ModelEnv
from pipeline.policy.check import SimCheck
from pipeline.policy.sim_env import SimWindowEnv
from pipeline.policy.train import train_policy

KEYS = ("return", "q", "entropy", "sim.distance_high", "sim.distance_low", "sim.distance_split", "sim.lockup_share",
        "sim.return", "sim.score")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=3000)
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a setting of params.yaml policy (SACParams or PolicyTrainParams), e.g. n_step=5")
    ap.add_argument("--only", choices=("model", "simulator"), help="run one of the two")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    params = load_params()
    for kv in a.set:  # validated with the rest of the section
        key, value = kv.split("=", 1)
        params["policy"][key] = yaml.safe_load(value)
    cfg = policy_config(params)
    model = checkpoint.load("data/dynamics")
    norm = {"obs_mean": model.obs_mean, "obs_std": model.obs_std}
    tp = dataclasses.replace(cfg.train, iterations=a.iterations, eval_every=a.eval_every, seed=cfg.seeds[0])
    sp = cfg.sac
    check = SimCheck(cfg.check_speed_kmh, cfg.check_seeds)
    train = load_split("data/decoded", "train")
    envs = {"model": ModelEnv(model, train, model.cfg.h, tp.envs, tp.h_max,
                              seed=tp.seed, braking_starts=True),
            "simulator": SimWindowEnv(tp.envs, model.cfg.h, tp.h_max, seed=tp.seed)}
    final = {}
    print(f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, {a.threads} threads")
    print(f"# {tp}\n# {sp}")
    for name, env in envs.items():
        if a.only and name != a.only:
            continue
        p = tp if name == "model" else dataclasses.replace(tp, aug_low_kmh=0.0, aug_high_kmh=0.0)
        t0 = time.time()
        _, recs = train_policy(env, norm, cfg.steering_ratio, cfg.wheelbase_m, p, sp, check.policy,
                               progress=False, recorded=train)
        print(f"## SAC in the {name} ({time.time() - t0:.0f} s)")
        print("| iteration | " + " | ".join(KEYS) + " |\n|---|" + "---|" * len(KEYS))
        for r in recs:
            print(f"| {r['iteration']} | " + " | ".join(f"{r.get(k, float('nan')):.3g}" for k in KEYS) + " |")
        final[name] = min(r["sim.score"] for r in recs)
    if len(final) < 2:
        return
    print(f"best simulator score: model-trained {final['model']:.3g}, simulator-trained {final['simulator']:.3g}, "
          f"ratio {final['model'] / final['simulator']:.2f}")


if __name__ == "__main__":
    main()
