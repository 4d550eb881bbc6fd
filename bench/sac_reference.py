"""SAC in the learned model vs SAC in the simulator (the true dynamics), side by side, same loop and budget.

The model-based run is what the ``train_policy`` stage does; the simulator run is the reference it cannot beat:
the same ``train_policy`` loop with ``SimWindowEnv`` in place of ``ModelEnv``. Both check their policy on the
simulated car every window; the script prints both learning curves and the ratio of final simulator scores
(model-trained / simulator-trained; 1.0 = the model costs nothing). Uses ``params.yaml:policy`` and
``data/dynamics`` (its normalisation; the model run also its dynamics and ``data/decoded``). The simulator run
keeps the speed augmentation only where it preserves slip (``aug_mode: scale``): its stops run at 40 km/h.
Both runs mix ``recorded_share`` of each batch from the recorded braking steps, as the stage does.

``--out DIR`` writes, per run, the window with the best simulator check as a policy folder ``DIR/policy`` (the
simulator run; ``DIR/policy_model`` for the model run) and the curves as ``DIR/curves_<run>.csv``: a folder that
``reinvbc evaluate --policy DIR/policy`` and ``reinvbc simulate --policy DIR/policy`` take.
Usage: ``python bench/sac_reference.py [--iterations 3000] [--eval-every 500] [--seed 3] [--out DIR]
[--only simulator] [--set recorded_share=0] [--model data/dynamics]``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import platform
import time
from pathlib import Path

import torch
import yaml

from pipeline.config import load_params, policy_config
from pipeline.dynamics import checkpoint
from pipeline.dynamics.data import Normaliser, load_split
from pipeline.dynamics.env import ModelEnv
from pipeline.policy import checkpoint as policy_checkpoint
from pipeline.policy.act import Policy
from pipeline.policy.check import SimCheck, bar_score
from pipeline.policy.sim_env import SimWindowEnv
from pipeline.policy.train import PolicyTrainParams, train_policy

KEYS = ("return", "reward_paper", "q", "entropy", "sim.objective", "sim.distance_high", "sim.distance_low",
        "sim.distance_split", "sim.deviation_max", "sim.lockup_share", "sim.return", "sim.score", "sim.bar")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=3000)
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, help="SAC seed (default: the first of params.yaml policy.seeds)")
    ap.add_argument("--out", type=Path, help="write the best-checked policy folder(s) and the curves here")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a setting of params.yaml policy (SACParams or PolicyTrainParams), e.g. n_step=5")
    ap.add_argument("--only", choices=("model", "simulator"), help="run one of the two")
    ap.add_argument("--sim-speed", type=float, nargs=2, metavar=("LO", "HI"), default=(40.0, 40.0),
                    help="braking speeds of the simulator run, km/h (default: 40 40, the data's); with a range "
                         "the speed augmentation is off there (the stops themselves vary)")
    ap.add_argument("--select", choices=("score", "bar"), default="score",
                    help="which window DIR/policy is: best check score (sim.score) or best by the ABS bar on the "
                         "check (sim.bar: worst distance ratio to abs plus lock-up and deviation penalties)")
    ap.add_argument("--windows", action="store_true", help="also write every window's policy, DIR/windows_<run>/IT")
    ap.add_argument("--model", default="data/dynamics", help="the dynamics model folder the model run trains in")
    a = ap.parse_args()
    if a.windows and not a.out:
        ap.error("--windows writes into --out DIR: give --out")
    torch.set_num_threads(a.threads)
    params = load_params()
    for kv in a.set:  # validated with the rest of the section
        key, value = kv.split("=", 1)
        params["policy"][key] = yaml.safe_load(value)
    cfg = policy_config(params)
    train = load_split("data/decoded", "train")
    model = checkpoint.load(a.model) if a.only != "simulator" else None
    fit = Normaliser.fit(train)  # what the model normalises with (its training split)
    norm = {"obs_mean": fit.obs_mean, "obs_std": fit.obs_std}
    h = model.cfg.h if model else int(params["dynamics"]["h"])
    seed = cfg.seeds[0] if a.seed is None else a.seed
    tp = dataclasses.replace(cfg.train, iterations=a.iterations, eval_every=a.eval_every, seed=seed)
    sp = cfg.sac
    check = SimCheck.of(cfg)
    ref = check.baseline("abs")  # the bar's reference on the check (sim.bar)

    def save(policy: Policy, folder: Path, run: str, p: PolicyTrainParams, iteration: int, rec: dict[str, float],
             selected_by: str) -> None:
        policy_checkpoint.save(policy, folder, sp.hidden, {
            "trained_in": run, "seed": seed, "iteration": iteration, "sim_score": rec["sim.score"],
            "sim_bar": rec["sim.bar"], "selected_by": selected_by,
            "settings": {**dataclasses.asdict(p), **dataclasses.asdict(sp)}})

    envs = {"model": lambda: ModelEnv(model, train, h, tp.envs, tp.h_max, seed=tp.seed, braking_starts=True),
            "simulator": lambda: SimWindowEnv(tp.envs, h, tp.h_max, seed=tp.seed, speed_kmh=tuple(a.sim_speed))}
    final = {}
    print(f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, {a.threads} threads")
    print(f"# {tp}\n# {sp}")
    for name, make_env in envs.items():
        if a.only and name != a.only:
            continue
        real_speeds = a.sim_speed[0] != a.sim_speed[1]
        keep_aug = name == "model" or (tp.aug_mode == "scale" and not real_speeds)
        p = tp if keep_aug else dataclasses.replace(tp, aug_low_kmh=0.0, aug_high_kmh=0.0)
        best: dict = {"score": math.inf}
        best_bar: dict = {"score": math.inf}

        def keep(iteration: int, rec: dict[str, float], policy: Policy, best: dict = best,
                 best_bar: dict = best_bar, name: str = name, p: PolicyTrainParams = p) -> None:
            rec["sim.bar"] = bar_score(rec, ref)
            print(f"# window {iteration}: " + ", ".join(f"{k} {rec.get(k, float('nan')):.3g}" for k in KEYS),
                  flush=True)
            for b, key in ((best, "sim.score"), (best_bar, "sim.bar")):
                if rec[key] < b["score"]:
                    b.update(score=rec[key], iteration=iteration, policy=policy.frozen(), rec=dict(rec))
            if a.out and a.windows:
                save(policy.frozen(), a.out / f"windows_{name}" / str(iteration), name, p, iteration, rec, "window")

        t0 = time.time()
        _, recs = train_policy(make_env(), norm, cfg.steering_ratio, cfg.wheelbase_m, p, sp, check.policy,
                               log=keep, progress=False, recorded=train)
        print(f"## SAC in the {name} ({time.time() - t0:.0f} s), seed {seed}")
        print("| iteration | " + " | ".join(KEYS) + " |\n|---|" + "---|" * len(KEYS))
        for r in recs:
            print(f"| {r['iteration']} | " + " | ".join(f"{r.get(k, float('nan')):.3g}" for k in KEYS) + " |")
        print(f"best simulator check: iteration {best['iteration']}, score {best['score']:.3g}; by the ABS bar: "
              f"iteration {best_bar['iteration']}, {best_bar['score']:.3g}")
        final[name] = best["score"]
        if a.out:
            folder = a.out / ("policy" if name == "simulator" else "policy_model")
            chosen = best_bar if a.select == "bar" else best
            save(chosen["policy"], folder, name, p, chosen["iteration"], chosen["rec"], a.select)
            with open(a.out / f"curves_{name}.csv", "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=sorted({k for r in recs for k in r}))
                w.writeheader()
                w.writerows(recs)
            print(f"wrote {folder}")
    if len(final) < 2:
        return
    print(f"best simulator score: model-trained {final['model']:.3g}, simulator-trained {final['simulator']:.3g}, "
          f"ratio {final['model'] / final['simulator']:.2f}")


if __name__ == "__main__":
    main()
