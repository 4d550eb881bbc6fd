"""Can any controller stop the high-to-low friction jump without the contract's wheel lock-up?

An oracle that knows when the jump comes: ``abs`` until ``k`` control steps after brake onset, then every wheel
kept just below ``--cap`` MPa (decrease above it, increase from 0.5 MPa below it, else hold) for the rest of the
stop, swept over ``k``; beside it ``abs`` and the slip inner loop's fixed targets. A reactive controller sees the
jump only once a wheel has started to lock, and from ~10 MPa (dry asphalt) to a pressure wet basalt carries takes
~8 ``decrease`` cycles: the front wheels stay locked beyond the contract's 0.1 s whatever it does then. Only
releasing before the jump avoids the lock-up.
Usage: ``python bench/jump_lock.py [--cap 2.5] [--repetitions 5] [--seed 21]`` (the evaluation's suite seeds).
"""

from __future__ import annotations

import argparse
import platform

import numpy as np

from pipeline.contract import DT_CONTROL, OBS_CHANNELS, PRESSURE_CHANNELS, Valve
from pipeline.evaluate.suites import Suite, run_suite
from pipeline.metrics import BRAKE_ONSET_N
from pipeline.policy.act import FixedChoices, PolicyController
from pipeline.sim.controllers import Controller, make_controller
from pipeline.sim.scenarios import scenario

I_P = [OBS_CHANNELS.index(c) for c in PRESSURE_CHANNELS]
I_FB = OBS_CHANNELS.index("f_brake")
BAND_MPA = 0.5  #: the oracle builds again from this far below its cap (MPa)


class CapAfter(Controller):
    """``abs`` until ``k`` control steps after brake onset, then every wheel kept just below ``cap_mpa``."""

    def __init__(self, k: int, cap_mpa: float) -> None:
        self.k, self.cap, self.inner = k, cap_mpa, make_controller("abs")

    def reset(self, seeds: np.ndarray) -> None:
        super().reset(seeds)
        self.inner.reset(seeds)
        self.braking = np.zeros(len(seeds), dtype=int)

    def act(self, obs: np.ndarray) -> np.ndarray:
        codes = self.inner.act(obs)
        self.braking += obs[:, I_FB] > BRAKE_ONSET_N
        p = obs[:, I_P]
        capped = np.where(p > self.cap, int(Valve.DECREASE),
                          np.where(p < self.cap - BAND_MPA, int(Valve.INCREASE), int(Valve.HOLD)))
        return np.where((self.braking >= self.k)[:, None], capped, codes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cap", type=float, default=2.5, help="pressure the oracle holds after its step (MPa)")
    ap.add_argument("--repetitions", type=int, default=5)
    ap.add_argument("--seed", type=int, default=21)
    a = ap.parse_args()
    name = "high_to_low_straight"
    suite = Suite("jump", (name,))
    ctls: dict[str, Controller] = {"abs": make_controller("abs")}
    ctls |= {f"slip_yaw target {t}": PolicyController(FixedChoices((c,) * 4, "slip_yaw"))
             for c, t in ((1, 0.06), (2, 0.10), (3, 0.14))}
    ctls |= {f"oracle: abs, <= {a.cap} MPa from {k * DT_CONTROL:.2f} s": CapAfter(k, a.cap)
             for k in (45, 40, 35, 30, 25)}
    res = run_suite(suite, ctls, a.repetitions, a.seed).results[name]
    print(f"# {platform.machine()}, {name} at {scenario(name).ood_speed_kmh:.0f} km/h (jump "
          f"{scenario(name).jump_after_onset_m:.0f} m after onset), {a.repetitions} noise seeds, seed {a.seed}")
    print("| controller | runs with a lock-up | longest lock per wheel fl / fr / rl / rr (s) | distance (m) |\n"
          "|---|---|---|---|")
    for n, runs in res.items():
        lock = np.max([m["lock_time_per_wheel_s"] for m in runs], axis=0)
        print(f"| {n} | {sum(m['lockup'] for m in runs)} of {len(runs)} | {' / '.join(f'{x:.2f}' for x in lock)} "
              f"| {np.mean([m['distance_m'] for m in runs]):.2f} |")


if __name__ == "__main__":
    main()
