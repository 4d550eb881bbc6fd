"""The learned model in closed loop from the brake onset against the car (issue "A learned model that is right in
closed loop from the brake onset"): per in-distribution surface (40 km/h, 5 noise seeds, the evaluation's suite
seed 21) each controller brakes the simulated car, and the model from the car's own onset window with the same
driver inputs, the controller acting on the model's predictions; a physics graph draws the worlds fitted on that
surface's recorded runs (``closed_loop.surface_worlds``). Prints the stopping distances (mean, and the model's
ratio to the car's), the lock-up verdicts (runs with a lock-up, the contract's definition), and, with every valve
in ``decrease`` from the onset, the mean deceleration over the first 2 s in the model and on the car.
Usage: ``python bench/model_closed_loop.py MODEL_DIR [MODEL_DIR2 ...] [--policy DIR/policy ...]``.
"""

from __future__ import annotations

import argparse
import platform

import numpy as np
import torch

from pipeline.contract import DT_CONTROL, OBS_CHANNELS, WHEEL_SPEED_CHANNELS, Valve
from pipeline.dataset import read_manifest
from pipeline.dynamics import checkpoint
from pipeline.dynamics.closed_loop import surface_worlds
from pipeline.dynamics.env import ModelEnv, onset_index
from pipeline.evaluate.model_gap import distance_to_stop, grid_episodes
from pipeline.metrics import lock_times
from pipeline.policy import checkpoint as policy_checkpoint
from pipeline.policy.act import PolicyController, rollout_act
from pipeline.sim.controllers import Controller, make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import IN_DISTRIBUTION, make_episode, scenario

I_V, I_AX = OBS_CHANNELS.index("v"), OBS_CHANNELS.index("ax")
I_W = [OBS_CHANNELS.index(c) for c in WHEEL_SPEED_CHANNELS]
H_MAX, RELEASED_S = 600, 2.0


class AllDecrease(Controller):
    """Every valve in ``decrease`` from the first step: the brakes released whatever the driver does."""

    name = "all_decrease"

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.full((obs.shape[0], 4), int(Valve.DECREASE), dtype=np.int64)


def controllers(policies: list[str]) -> dict[str, tuple]:
    """name -> (car controller, a factory of the model side's act function)."""
    def codes(name):
        def make():
            c = AllDecrease() if name == "all_decrease" else make_controller(name)
            c.reset(np.arange(5, dtype=np.uint64))
            return lambda w: torch.as_tensor(c.act(w[:, -1].cpu().numpy()))
        return make
    out = {n: (AllDecrease() if n == "all_decrease" else make_controller(n), codes(n))
           for n in ("rule", "abs", "all_decrease")}
    for folder in policies:
        pol = policy_checkpoint.load(folder)
        out[folder] = (PolicyController(pol), lambda pol=pol: rollout_act(pol))
    return out


def compare(model, manifest, name: str, car: Controller, act_factory, sc: str, reps: int, seed: int) -> dict:
    """One controller on one scenario: car and model from the same onsets."""
    trace = run_episodes([make_episode(sc, 40.0, seed=seed * 1000 + r) for r in range(reps)], car)
    data = grid_episodes(trace)
    h = model.cfg.h
    t0 = onset_index(data.obs, h)
    with surface_worlds(model, manifest, scenario(sc).surface):
        env = ModelEnv(model, data, h, reps, h_max=H_MAX, v_eps=1.0, seed=seed)
        window = env.reset_at(torch.arange(reps), t0)
        obs, _ = env.run(window, act_factory(), H_MAX)
    pred = torch.cat([window[:, -1:], obs], 1).numpy()
    n_rel = int(RELEASED_S / DT_CONTROL)
    row = {"car_m": [], "model_m": [], "car_lock": 0, "model_lock": 0, "car_ax": [], "model_ax": []}
    for i in range(reps):
        rec = data.obs[i, int(t0[i]):int(data.length[i])].numpy()
        for side, x in (("car", rec), ("model", pred[i])):
            row[f"{side}_m"].append(distance_to_stop(x[:, I_V])[0])
            row[f"{side}_lock"] += bool(lock_times(x[:, I_V], x[:, I_W], DT_CONTROL).sum() > 0)
            row[f"{side}_ax"].append(float(x[1:n_rel + 1, I_AX].mean()))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+", help="dynamics model folders (model.pt + config.json)")
    ap.add_argument("--policy", nargs="*", default=[], help="policy folders to brake with as well")
    ap.add_argument("--repetitions", type=int, default=5)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--decoded", default="data/decoded", help="the dataset the models were trained on")
    a = ap.parse_args()
    torch.set_num_threads(2)
    manifest = read_manifest(a.decoded)
    ctls = controllers(a.policy)
    print(f"# {platform.machine()}, torch {torch.__version__}, 40 km/h, {a.repetitions} noise seeds, seed {a.seed}")
    for folder in a.models:
        model = checkpoint.load(folder)
        kind = "physics" if model.cfg.physics else "gru"
        print(f"\n## {folder} ({kind})\n")
        print("| controller | surface | car (m) | model (m) | model / car | lock-up car | lock-up model | "
              f"mean ax first {RELEASED_S:.0f} s, car / model (m/s²) |\n|---|---|---|---|---|---|---|---|")
        for name, (car, act) in ctls.items():
            for sc in IN_DISTRIBUTION:
                r = compare(model, manifest, name, car, act, sc, a.repetitions, a.seed)
                c, m = np.mean(r["car_m"]), np.mean(r["model_m"])
                print(f"| {name} | {scenario(sc).surface} | {c:.2f} | {m:.2f} | {m / c:.3f} | "
                      f"{r['car_lock']}/{a.repetitions} | {r['model_lock']}/{a.repetitions} | "
                      f"{np.mean(r['car_ax']):.2f} / {np.mean(r['model_ax']):.2f} |", flush=True)


if __name__ == "__main__":
    main()
