"""The learned model in closed loop from the brake onset against the car (issue "A learned model that is right in
closed loop from the brake onset"): per in-distribution surface (40 km/h, 5 noise seeds, the evaluation's suite
seed 21) each controller brakes the simulated car, and the model from the car's own onset window with the same
driver inputs, the controller acting on the model's predictions (``model_gap.model_vs_sim``: a physics graph
draws the worlds fitted on that surface's recorded runs, ``--draws`` per car run, and its figures are the means
over them; the model's lock-ups count the share of draws). Prints the stopping distances (mean, and the model's
ratio to the car's), the lock-up verdicts (runs with a lock-up, the contract's definition), and, with every valve
in ``decrease`` from the onset, the mean deceleration in the model and on the car over their common length.
Usage: ``python bench/model_closed_loop.py MODEL_DIR [MODEL_DIR2 ...] [--policy DIR/policy ...]``.
"""

from __future__ import annotations

import argparse
import platform

import numpy as np
import torch

from pipeline.contract import Valve
from pipeline.dynamics import checkpoint
from pipeline.dynamics.env import controller_act
from pipeline.evaluate.model_gap import model_vs_sim
from pipeline.policy import checkpoint as policy_checkpoint
from pipeline.policy.act import PolicyController, rollout_act
from pipeline.sim.controllers import Controller, make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode, scenario

H_MAX = 600  #: model steps (12 s): the released brakes roll on


class AllDecrease(Controller):
    """Every valve in ``decrease`` from the first step: the brakes released whatever the driver does."""

    name = "all_decrease"

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.full((obs.shape[0], 4), int(Valve.DECREASE), dtype=np.int64)


def controllers(policies: list[str]) -> dict[str, tuple]:
    """name -> (a factory of the car controller, a factory of the model side's act function for n episodes)."""
    def car(name):
        return AllDecrease if name == "all_decrease" else lambda: make_controller(name)
    out = {n: (car(n), lambda k, n=n: controller_act(car(n)())) for n in ("rule", "abs", "all_decrease")}
    for folder in policies:
        pol = policy_checkpoint.load(folder)
        out[folder] = (lambda pol=pol: PolicyController(pol), lambda k, pol=pol: rollout_act(pol))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+", help="dynamics model folders (model.pt + config.json)")
    ap.add_argument("--policy", nargs="*", default=[], help="policy folders to brake with as well")
    ap.add_argument("--repetitions", type=int, default=5)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--draws", type=int, default=8,
                    help="model roll-outs per car run (a physics graph's worlds, a latent's draws)")
    a = ap.parse_args()
    torch.set_num_threads(2)
    ctls = controllers(a.policy)
    print(f"# {platform.machine()}, torch {torch.__version__}, 40 km/h, {a.repetitions} noise seeds, seed {a.seed}")
    traces = {(name, sc): run_episodes([make_episode(sc, 40.0, seed=a.seed * 1000 + r)
                                        for r in range(a.repetitions)], car())
              for name, (car, _) in ctls.items() for sc in IN_DISTRIBUTION}
    for folder in a.models:
        model = checkpoint.load(folder)
        print(f"\n## {folder} ({'physics' if model.cfg.physics else 'gru'})\n")
        print("| controller | surface | car (m) | model (m) | model / car | lock-up car | lock-up model | "
              "mean deceleration, car / model (m/s²) |\n|---|---|---|---|---|---|---|---|")
        for (name, sc), trace in traces.items():
            rows = model_vs_sim(model, trace, ctls[name][1], model.cfg.h, h_max=H_MAX,
                                draws=a.draws if model.cfg.physics or model.cfg.latent else 1, seed=a.seed)
            c, m = (np.mean([r[f"distance_{k}_m"] for r in rows]) for k in ("sim", "model"))
            lock = {k: sum(r[f"lock_{k}"] for r in rows) for k in ("sim", "model")}
            dec = {k: np.mean([r[f"decel_{k}_mps2"] for r in rows]) for k in ("sim", "model")}
            cells = [name, scenario(sc).surface, f"{c:.2f}", f"{m:.2f}", f"{m / c:.3f}",
                     f"{lock['sim']:.0f}/{len(rows)}", f"{lock['model']:.1f}/{len(rows)}",
                     f"{dec['sim']:.2f} / {dec['model']:.2f}"]
            print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
