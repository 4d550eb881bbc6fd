"""How late each decoded channel is, and how late a valve code acts, on the 50 Hz grid (issue "A learned model that
is right in closed loop from the brake onset"): the starting point of the physics graph's fitted timing
(``dynamics.timing``).

- From the decoded data alone (what a user with real logs can run): after two rows of ``hold`` a wheel's code goes to
  ``decrease``; the share of the pressure's fall that shows in the next row tells how late in its step the code
  acts (share ``q`` of a step under the new code: ``(1 - q) x 20 ms``).
- Against the simulated car (``--truth``): the campaign is run again with the same seeds and each decoded channel
  is matched to the car's true signal by the delay with the least squared error.

Prints the entries of ``dynamics.timing`` (ms after the pressure readings). Usage: ``python bench/bus_timing.py
[--decoded data/decoded] [--truth] [--raw data/raw]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pipeline.contract import DT_CONTROL, OBS_CHANNELS, WHEELS
from pipeline.dataset import read_episode, read_manifest
from pipeline.dynamics.physics import TIMING_KEYS

CHANNELS = ("v", "w_fl", "w_rl", "p_fl", "p_rl", "ax", "f_brake")
HOLD, DECREASE = 0, 2  #: the contract's valve codes


def valve_share(decoded: Path) -> tuple[float, int]:
    """The mean share of a ``decrease``'s first two steps of pressure fall that shows in the first, after two rows
    of ``hold`` above 3 MPa, and the number of such switches."""
    first, second = [], []
    for path in read_manifest(decoded)["path"]:
        df, _ = read_episode(decoded / path)
        for w in WHEELS:
            u, p = df[f"u_{w}"].to_numpy(), df[f"p_{w}"].to_numpy()
            k = np.arange(2, len(u) - 3)
            hit = (u[k] == DECREASE) & (u[k - 1] == HOLD) & (u[k - 2] == HOLD) & (p[k] > 3.0) & (u[k + 1] == DECREASE)
            first += list(p[k[hit] + 1] - p[k[hit]])
            second += list(p[k[hit] + 2] - p[k[hit] + 1])
    return float(np.mean(first) / np.mean(second)), len(first)


def channel_delays(decoded: Path, raw: Path) -> dict[str, float]:
    """Per channel the median delay (s) of the decoded grid behind the simulated car's true signal."""
    from pipeline.config import collect_config, load_params
    from pipeline.sim.campaign import plan_campaign
    from pipeline.sim.controllers import make_controller
    from pipeline.sim.runner import run_episodes
    from pipeline.sim.sensors import SensorParams
    from pipeline.sim.simulator import SimConfig

    cfg = collect_config(load_params())
    man = read_manifest(decoded).set_index("episode_id")
    plans = plan_campaign(cfg.campaign)
    found: dict[str, list[float]] = {c: [] for c in CHANNELS}
    shifts = np.arange(0.0, 0.0405, 0.0005)
    for ctrl in sorted({p.controller for p in plans}):
        batch = [p for p in plans if p.controller == ctrl]
        trace = run_episodes([p.spec for p in batch], make_controller(ctrl),
                             SimConfig(sensors=SensorParams(noise_scale=cfg.noise_scale)))
        for i, plan in enumerate(batch):
            row = man.loc[f"{cfg.campaign.name}.{plan.run_id}.0"]
            sheet = json.loads((raw / cfg.campaign.name / f"{plan.run_id}.blf.json").read_text())
            df, _ = read_episode(decoded / row["path"])
            grid = row["t0_log_s"] - sheet["start_time"] + df["t"].to_numpy()  # the rows' times on the car's clock
            n = int(trace.n_frames[i])
            t_car = np.arange(n) * trace.dt_frame
            for c in CHANNELS:
                truth = trace.truth[i, :n, OBS_CHANNELS.index(c)]
                err = [np.mean((np.interp(grid - s, t_car, truth) - df[c].to_numpy()) ** 2) for s in shifts]
                found[c].append(float(shifts[int(np.argmin(err))]))
    return {c: float(np.median(v)) for c, v in found.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--decoded", type=Path, default=Path("data/decoded"))
    ap.add_argument("--raw", type=Path, default=Path("data/raw"))
    ap.add_argument("--truth", action="store_true", help="also match every channel to the simulated car's truth")
    a = ap.parse_args()
    share, n = valve_share(a.decoded)
    step_ms = 1000.0 * DT_CONTROL
    valve = (1.0 - share) * step_ms
    print(f"valve codes: {n} hold -> decrease switches; {share:.2f} of the fall in the first step: a code acts "
          f"{valve:.1f} ms into its step")
    if a.truth:
        d = {c: 1000.0 * s for c, s in channel_delays(a.decoded, a.raw).items()}
        print("delay behind the car (ms): " + ", ".join(f"{c} {v:.1f}" for c, v in d.items()))
        p = (d["p_fl"] + d["p_rl"]) / 2
        timing = (d["v"] - p, (d["w_fl"] + d["w_rl"]) / 2 - p, valve)
        print("dynamics.timing: {" + ", ".join(f"{k}: {v:.1f}" for k, v in zip(TIMING_KEYS, timing, strict=True))
              + "}")


if __name__ == "__main__":
    main()
