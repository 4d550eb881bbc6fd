"""What the recordings tell about the tyre, and what a physics graph made of it (issue "A learned model that is right
in closed loop from the brake onset"). On the high- and low-friction straights (40 km/h, noise seeds 5–7), per
controller: the car's used friction per wheel against its slip in bins (truth channels ``mu_*``; the count in
brackets), the measured slip's bias against the true one by speed (the ground-speed sensor reads 10 ms after the
wheel speeds), and, with a physics graph's folder, its tyre curve at the mean world of each controller's runs per
surface. Usage: ``python bench/tyre_identification.py [MODEL_DIR]``.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from pipeline.contract import WHEELS
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode, scenario
from pipeline.sim.simulator import TRUTH_CHANNELS

BINS = np.array([0, .02, .04, .06, .08, .1, .13, .17, .22, .3, .45, .7, .95, 1.01])  #: slip bins
SPEEDS = ((30, 42), (20, 30), (10, 20), (4, 10))  #: km/h bands of the bias table


def slip(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    return (v - w) / np.maximum(v, 3.6)


def main() -> None:
    edges = zip(BINS[:-1], BINS[1:], strict=True)
    print("| surface | controller | " + " | ".join(f"{a:.2f}–{b:.2f}" for a, b in edges)
          + " |\n|---|---|" + "---|" * (len(BINS) - 1))
    bias = []
    for sc in IN_DISTRIBUTION[:2]:
        for ctl in ("rule", "abs", "random"):
            tr = run_episodes([make_episode(sc, 40.0, seed=5 + r) for r in range(3)], make_controller(ctl))
            v, vm = tr.channel("v"), tr.channel("v", truth=False)
            ok = v > 10
            s = np.concatenate([slip(v, tr.channel(f"w_{w}"))[ok] for w in WHEELS])
            mu = np.concatenate([tr.truth[:, :, TRUTH_CHANNELS.index(f"mu_{w}")][ok] for w in WHEELS])
            idx = np.digitize(s, BINS) - 1
            cells = [f"{mu[idx == b].mean():.2f} ({(idx == b).sum()})" if (idx == b).any() else "–"
                     for b in range(len(BINS) - 1)]
            print(f"| {scenario(sc).surface} | {ctl} | " + " | ".join(cells) + " |")
            if ctl == "abs":
                braking = tr.channel("f_brake") > 100
                for lo, hi in SPEEDS:
                    sel = braking & (v > lo) & (v < hi)
                    err = [(slip(vm, tr.channel(f"w_{w}", truth=False)) - slip(v, tr.channel(f"w_{w}")))[sel]
                           for w in ("fl", "rl")]
                    bias.append((scenario(sc).surface, f"{lo}–{hi}", *(float(e.mean()) for e in err)))
    print("\n| surface (abs) | speed (km/h) | measured − true slip, front | rear |\n|---|---|---|---|")
    for row in bias:
        print(f"| {row[0]} | {row[1]} | {row[2]:+.4f} | {row[3]:+.4f} |")
    if len(sys.argv) > 1:
        from pipeline.dynamics import checkpoint

        model = checkpoint.load(sys.argv[1])
        if not model.cfg.physics:
            raise SystemExit(f"{sys.argv[1]}: not a physics graph (dynamics.graph: physics); it has no tyre curve")
        centres = torch.tensor((BINS[:-1] + BINS[1:]) / 2, dtype=torch.float32)[:, None].repeat(1, 4)
        print(f"\n| {sys.argv[1]}: runs | " + " | ".join(f"{c:.3f}" for c in centres[:, 0].tolist())
              + " |\n|---|" + "---|" * len(centres))
        with torch.no_grad():
            worlds = model.physics.worlds()
            for tag in ("random_high", "rule_high", "random_low", "rule_low"):
                rows = [i for i, e in enumerate(model.cfg.worlds) if tag in e]
                if rows:
                    mean = worlds[rows].mean(0, keepdim=True).repeat(len(centres), 1)
                    curve = model.physics.tyre(centres, mean)[0][:, 0]
                    print(f"| {tag} | " + " | ".join(f"{x:.2f}" for x in curve.tolist()) + " |")
            if model.physics.mode == "surface":
                print(_roads(model))


def _roads(model) -> str:
    """Markdown: each recorded surface's fitted curve per side (level, a, b, and mu(1) / peak) beside the
    simulator's road under it (Burckhardt c1, c2, c3 / c1; its split road has high friction on the left)."""
    from pipeline.sim.tyre import surface

    truth = {"high": ("dry_asphalt", "dry_asphalt"), "low": ("wet_basalt", "wet_basalt"),
             "split": ("dry_asphalt", "wet_basalt")}
    out = ["\n| surface | side | fitted mu | a | b | locked / peak | car's road | c1 | c2 | c3/c1 | locked / peak |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    ph = model.physics
    for label in sorted(set(model.cfg.surfaces) - {""}):
        row = ph.start_for([label])[0]  # the road's own world, no run's deviation
        for side, name in enumerate(("left", "right")):
            mu, a, b = (float(row[2 * k + side]) for k in range(3))
            s_peak = min(1.0, max(0.0, float(np.log(a / b) / a))) if b > 0 else 1.0
            peak = 1 - np.exp(-a * s_peak) - b * s_peak
            locked = 1 - np.exp(-a) - b
            road = truth.get(label, ("?", "?"))[side]
            ref = f"| {road} | – | – | – | – |"
            if road != "?":
                r = surface(road)
                ref = (f"| {road} | {r.c1:.2f} | {r.c2:.1f} | {r.c3 / r.c1:.3f} | "
                       f"{r.mu_locked / r.mu_peak:.2f} |")
            out.append(f"| {label} | {name} | {mu:.3f} | {a:.1f} | {b:.3f} | {locked / peak:.2f} " + ref)
    return "\n".join(out)


if __name__ == "__main__":
    main()
