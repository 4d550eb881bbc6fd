"""``reinvbc``: the command line of the ReinVBC pipeline. One thin subcommand per stage or tool."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DESCRIPTION = """\
ReinVBC: learn an anti-lock braking controller from test-track CAN logs by offline model-based RL.

Pipeline stages (run them all with `dvc repro`):
  collect     simulate the paper's 36-run campaign on the test car and write raw CAN logs

Tools:
  simulate    one braking run in the simulator: metrics, and optionally a CAN log and a plot
  params      write params.yaml for a profile (default, tiny, paper)
"""


def _cmd_collect(a: argparse.Namespace) -> int:
    from pipeline.stages import collect

    summary = collect.run(a.params, a.out, a.signals, a.metrics)
    print(json.dumps(summary["metrics"], indent=2))
    return 0


def _cmd_simulate(a: argparse.Namespace) -> int:
    import numpy as np

    from pipeline.canbus.dbc import file_sha256, load_dbc
    from pipeline.canbus.recorder import record_run, run_sheet
    from pipeline.canbus.signalmap import load_signal_map
    from pipeline.plots import braking_figure
    from pipeline.sim.campaign import TRACKS
    from pipeline.sim.controllers import make_controller
    from pipeline.sim.runner import run_episodes
    from pipeline.sim.scenarios import make_episode

    spec = make_episode(a.scenario, a.speed, TRACKS[a.track], seed=a.seed)
    trace = run_episodes([spec], make_controller(a.controller))
    m = trace.metrics(0).as_dict()
    m["ideal_distance_m"] = spec.ideal_distance_m()
    if a.log:
        smap = load_signal_map(a.signals)
        db = load_dbc(smap.dbc_path)
        sheet = run_sheet(trace, 0, run_id=Path(a.log).name.split(".")[0], split="test", campaign="adhoc",
                          track=a.track, dbc=smap.dbc_path.name, dbc_sha256=file_sha256(smap.dbc_path))
        record_run(trace, 0, a.log, db, smap, sheet, start_time=0.0)
        m["log"] = str(a.log)
    if a.plot:
        n = int(trace.n_frames[0])
        t = np.arange(n) * trace.dt_frame
        ch = {c: trace.channel(c)[0, :n] for c in ("v", "w_fl", "w_fr", "w_rl", "w_rr", "p_fl", "p_fr", "p_rl",
                                                    "p_rr")}
        u = trace.commands[0, : (n + 1) // 2]
        braking_figure(t, ch, f"{a.scenario} {a.speed:.0f} km/h, {a.controller}", a.plot, u,
                       np.arange(len(u)) * 0.02)
        m["plot"] = str(a.plot)
    if a.json:
        print(json.dumps(m, indent=2))
    else:
        for k, v in m.items():
            print(f"{k:24s} {v:.3f}" if isinstance(v, float) else f"{k:24s} {v}")
    return 0


def _cmd_params(a: argparse.Namespace) -> int:
    import yaml

    from pipeline.config import apply_profile, load_params

    merged = apply_profile(load_params(a.base), a.profile)
    text = f"# params.yaml for profile {a.profile!r} (written by `reinvbc params`)\n" + yaml.safe_dump(
        merged, sort_keys=False)
    if a.write:
        from pipeline.fileio import write_text

        write_text(a.write, text)
    else:
        sys.stdout.write(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from pipeline.sim.campaign import TRACKS
    from pipeline.sim.controllers import CONTROLLERS
    from pipeline.sim.scenarios import CATALOGUE

    p = argparse.ArgumentParser(prog="reinvbc", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("collect", help="run the data-collection campaign (DVC stage)",
                       description="Simulate the campaign of params.yaml:collect and write raw CAN logs with run "
                                   "sheets to OUT/<campaign>/ (atomically: a crash leaves the old folder).")
    c.add_argument("--params", default="params.yaml", help="parameter file (default: %(default)s)")
    c.add_argument("--out", default="data/raw", help="root of raw campaigns (default: %(default)s)")
    c.add_argument("--signals", default="data/dbc/signals.yaml",
                   help="signal map; names the DBC (default: %(default)s)")
    c.add_argument("--metrics", default="metrics/collect.json", help="DVC metrics file (default: %(default)s)")
    c.set_defaults(func=_cmd_collect)

    s = sub.add_parser("simulate", help="one braking run in the simulator",
                       description="Simulate one emergency stop and print its braking metrics (distance, "
                                   "deviation, lock-up, stopping efficiency).")
    s.add_argument("--scenario", required=True, choices=sorted(CATALOGUE), help="catalogue scenario")
    s.add_argument("--speed", type=float, default=None, help="braking speed km/h (default: the paper's OOD speed)")
    s.add_argument("--controller", default="abs", choices=sorted(CONTROLLERS), help="(default: %(default)s)")
    s.add_argument("--track", default="test_track", choices=sorted(TRACKS), help="surfaces (default: %(default)s)")
    s.add_argument("--seed", type=int, default=0, help="sensor-noise and random-controller seed")
    s.add_argument("--log", type=Path, help="also write the run as a CAN log (.blf/.asc/.log/.trc/.csv)")
    s.add_argument("--signals", default="data/dbc/signals.yaml", help="signal map for --log")
    s.add_argument("--plot", type=Path, help="also write a PNG of speeds, slips, pressures and valve codes")
    s.add_argument("--json", action="store_true", help="print metrics as JSON")
    s.set_defaults(func=_cmd_simulate)

    pr = sub.add_parser("params", help="params.yaml for a profile",
                        description="Merge profiles/<PROFILE>.yaml over the base parameters.")
    pr.add_argument("--profile", default="default", help="default | tiny | paper")
    pr.add_argument("--base", default="params.yaml", help="(default: %(default)s)")
    pr.add_argument("--write", type=Path, help="write here instead of printing")
    pr.set_defaults(func=_cmd_params)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"reinvbc {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
