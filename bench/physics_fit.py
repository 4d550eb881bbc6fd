"""Train a physics graph on ``data/decoded`` outside the pipeline and print its fit (issue "A learned model that is
right in closed loop from the brake onset"): the fitted gains, tyre shape, sensor lags and each training run's
world. The recipe is the default profile's (``m = 64``, 30 epochs, seed 11); the best epoch is kept by the
open-loop error on the validation runs in the worlds' mean (the stage's ``train_dynamics`` fits a world to each
validation run first). Then ``bench/model_closed_loop.py OUT`` and ``bench/tyre_identification.py OUT``.
Usage: ``python bench/physics_fit.py OUT [--epochs 30] [--seed 11] [--sensor-lag] [--pitch] [--valve-delay]
[--worlds surface] [--substeps 5] [--car] [--coupled] [--planar] [--materials split=high,low] [--timing 15.5 5.5 18.5]
[--decoded DIR]``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import time

import torch

from pipeline.dataset import read_manifest
from pipeline.dynamics import checkpoint
from pipeline.dynamics.closed_loop import by_controller, loop_error
from pipeline.dynamics.data import Normaliser, load_split
from pipeline.dynamics.graph import graph_for
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.physics import CORNER0
from pipeline.dynamics.train import TrainParams, train
from pipeline.dynamics.validate import metrics, rollout
from pipeline.dynamics.worlds import gain
from pipeline.evaluate.rung import car_sheet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--sensor-lag", action="store_true", help="the speed sensors read late (dynamics.sensor_lag)")
    ap.add_argument("--worlds", choices=("run", "surface"), default="run",
                    help="one free world per run, or one world and tyre shape per surface (dynamics.worlds)")
    ap.add_argument("--world-spread", type=float, default=0.1,
                    help="surface worlds: a run's level within exp(+-this) of its surface's (dynamics.world_spread)")
    ap.add_argument("--pitch", action="store_true", help="the load transfer follows the body's pitch (dynamics.pitch)")
    ap.add_argument("--valve-delay", action="store_true", help="valve codes act late (dynamics.valve_delay)")
    ap.add_argument("--substeps", type=int, default=5, help="sub-steps of the equations per 20 ms (dynamics.substeps)")
    ap.add_argument("--car", action="store_true",
                    help="the test car's data sheet gives the wheel, brake, load and resistance gains (dynamics.car)")
    ap.add_argument("--coupled", action="store_true", help="the body gets the wheels' implicit tyre force")
    ap.add_argument("--planar", action="store_true", help="the body moves in the plane (needs --car)")
    ap.add_argument("--materials", nargs="*", default=[], metavar="SURFACE=LEFT,RIGHT",
                    help="surface worlds built from road materials, e.g. split=high,low (dynamics.materials)")
    ap.add_argument("--timing", type=float, nargs=3, metavar=("V_MS", "W_MS", "VALVE_MS"),
                    help="where the fitted lags of the ground and wheel speeds and the valve delay start, ms after "
                         "the pressure readings (dynamics.timing)")
    ap.add_argument("--decoded", default="data/decoded")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--select", choices=("open_loop", "closed_loop"), default="open_loop",
                    help="the kept model: best open loop, or best closed-loop check within 10 %% of it")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    tr, va = load_split(a.decoded, "train"), load_split(a.decoded, "val")
    norm = Normaliser.fit(tr)
    man = read_manifest(a.decoded).set_index("episode_id")
    cfg = ModelConfig(20, 128, (128, 128), 0.1, graph_for("physics", a.planar), worlds=tuple(tr.ids),
                      substeps=a.substeps,
                      surfaces=tuple(man.loc[e, "surface"] for e in tr.ids), sensor_lag=a.sensor_lag,
                      world_mode=a.worlds, world_spread=a.world_spread, pitch=a.pitch, valve_delay=a.valve_delay,
                      known=car_sheet().gains() if a.car else (), coupled=a.coupled, planar=a.planar,
                      materials=tuple((m.split("=")[0], *m.split("=")[1].split(",")) for m in a.materials),
                      timing=tuple(a.timing or ()))
    p = TrainParams(epochs=a.epochs, batch=128, lr=1e-3, m=64, curriculum=0.4, grad_clip=1.0, eval_every=3,
                    patience=4, seed=a.seed)
    p = dataclasses.replace(p, select=a.select)
    manifest = read_manifest(a.decoded)
    open_best = {"score": math.inf, "state": None}

    def validate(m) -> float:
        score = metrics(rollout(m, va, 20), va, 20, norm.obs_std)["normalised_rmse@full"]
        if score < open_best["score"]:
            open_best.update(score=score, state=copy.deepcopy(m.state_dict()))
        return score

    def check(m) -> float:
        res = by_controller(m, va, manifest, 20, draws=4, seed=a.seed)
        print("  closed loop:", {k: round(v, 3) for k, v in res.items() if k.endswith("distance_ratio")}, flush=True)
        return loop_error(res)

    torch.manual_seed(a.seed)
    t0 = time.time()
    model, _ = train(DynamicsModel(cfg, norm.state()), tr, p, validate,
                     lambda e, r: print(e, {k: round(v, 4) for k, v in r.items()}, flush=True), progress=False,
                     check=check)
    print(f"trained in {time.time() - t0:.0f} s")
    checkpoint.save(model, a.out)
    if a.select == "closed_loop" and open_best["state"] is not None:
        other = copy.deepcopy(model)
        other.load_state_dict(open_best["state"])
        checkpoint.save(other, f"{a.out}/open_loop")
    ph = model.physics
    with torch.no_grad():
        lag_v, lag_w = (20.0 * ph.lags()).tolist()
        print(f"sensor lag: ground speed {lag_v:.1f} ms, wheels {lag_w:.1f} ms; valve delay {20.0 * ph.delay():.1f} "
              "ms")
        if ph.pitch:
            wn, zeta, kappa = ph.pitch_gains().tolist()
            print(f"pitch: {wn / 6.2832:.2f} Hz, damping {zeta:.2f}, accelerometer gain {kappa:.3f}")
        if ph.planar:
            print(f"cornering stiffness / longitudinal: {CORNER0 * float(gain(ph.log_corner)):.3f}")
        print("run surface controller mu_left mu_right a_left a_right b_left b_right")
        for i, e in enumerate(tr.ids):
            row = " ".join(f"{x:.3f}" for x in ph.worlds()[i].tolist())
            print(f"{e} {man.loc[e, 'surface']} {man.loc[e, 'controller']} {row}")


if __name__ == "__main__":
    main()
