"""``reinvbc``: the command line of the ReinVBC pipeline. One thin subcommand per stage or tool."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from pipeline import server, ui
from pipeline.names import CONTROLLER_NAMES, SCENARIO_NAMES, TRACK_NAMES

TAGLINE = "ReinVBC: learn an anti-lock braking controller from test-track CAN logs by offline model-based RL."

#: every command, once: (group, ((name, one-line help), ...)); ``reinvbc --help`` lists them from here
COMMANDS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("Pipeline stages (`dvc repro` runs them in this order)", (
        ("collect", "simulate the data-collection campaign on the test car: raw CAN logs + run sheets"),
        ("decode", "raw CAN logs + DBC + signal map -> validated 50 Hz Parquet episodes, quality report"),
        ("train-dynamics", "the causal-graph GRU dynamics model (+ baselines), validated by full roll-outs"),
        ("train-policy", "discrete SAC in the learned model, checked in the simulator, registered in MLflow"),
        ("evaluate", "the policy vs abs / rule / no_control, in and out of distribution; promotion"),
    )),
    ("Your logs and single runs", (
        ("report", "braking report of one CAN log: distance, deviation, lock-up, efficiency; a figure"),
        ("simulate", "one braking run in the simulator: metrics, optionally a CAN log and a plot"),
    )),
    ("Deployment", (
        ("pull", "a promoted policy from the registry -> verified bundle (TorchScript + ONNX, DBC)"),
        ("control", "run a bundle as the onboard braking controller on a CAN bus"),
        ("sil", "software in the loop: simulator + HCU on a virtual bus, the bundle answers; faults"),
    )),
    ("Project", (
        ("iterate", "add the evaluation's campaign to the next dataset (the iteration loop)"),
        ("readme", "refresh the generated tables of README.md and docs/*.md from the stage outputs"),
        ("params", "profiles (default, tiny, paper): print one, put one in force for a run, take it back"),
        ("graph", "draw the dynamics model's causal graph (PNG)"),
        ("ui", "the MLflow UI over the project's store, opened on the runs; prints the pages' addresses"),
        ("server", "a team's tracking server on this machine to try out: PostgreSQL + mlflow server"),
    )),
)
SHORT_HELP = {name: text for _, rows in COMMANDS for name, text in rows}
#: relative default paths that ``decode``/``report`` take from the decode settings, not from argparse
IMPLICIT_PATHS = {"--signals": "data/dbc/signals.yaml"}
SCENARIOS_HELP = ", ".join(sorted(SCENARIO_NAMES))
ROOT = Path(__file__).resolve().parents[1]  #: the checkout this package runs from (the project root when editable)


def description() -> str:
    """``reinvbc --help``'s text: the tagline and every command once, grouped, in one aligned column."""
    width = max(len(name) for name in SHORT_HELP) + 2
    lines = [TAGLINE]
    for group, rows in COMMANDS:
        lines += ["", f"{group}:", *(f"  {name:<{width}}{text}" for name, text in rows)]
    return "\n".join(lines)


def _table(rows: list[tuple[str, ...]], right: set[int] = frozenset()) -> list[str]:
    """``rows`` (the first the header) as aligned text lines, columns in ``right`` right-aligned."""
    width = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  " + "  ".join(f"{c:>{w}}" if i in right else f"{c:<{w}}" for i, (c, w) in
                             enumerate(zip(r, width, strict=True))).rstrip() for r in rows]


def _cmd_collect(a: argparse.Namespace) -> int:
    from pipeline.stages import collect

    summary = collect.run(a.params, a.out, a.signals, a.metrics)
    m = summary["metrics"]
    if a.json:
        print(json.dumps(m, indent=2))
        return 0
    print(f"campaign {summary['campaign']}: {m['n_runs']} runs ({m['n_train']} train, {m['n_val']} validation), "
          f"{m['n_frames']} frames -> {Path(a.out) / summary['campaign']}")
    cells = sorted({k.rsplit(".", 1)[0] for k in m if k.endswith(".distance_m")})
    rows = [("controller", "surface", "distance", "deviation", "lock-up")]
    rows += [(*cell.split(".", 1), f"{m[f'{cell}.distance_m']:.2f} m", f"{m[f'{cell}.deviation_deg']:.2f} deg",
              f"{m[f'{cell}.lockup_share']:.0%}") for cell in cells]
    print("\n".join(["means per controller and surface:", *_table(rows, {2, 3, 4}),
                     f"per-run metrics: the run sheets {Path(a.out) / summary['campaign']}/*.json; {a.metrics}"]))
    return 0


def _decode_cfg(a: argparse.Namespace):
    import dataclasses

    from pipeline.config import DecodeConfig, decode_config, load_params

    cfg = decode_config(load_params(a.params)) if a.params else DecodeConfig()
    given = (("signals", a.signals), ("dbc", a.dbc), ("workers", getattr(a, "workers", None)))  # report: no workers
    over = {k: v for k, v in given if v is not None}
    if getattr(a, "strict", False):
        over["strict"] = True
    return dataclasses.replace(cfg, **over)


def _cmd_decode(a: argparse.Namespace) -> int:
    import dataclasses

    from pipeline.stages import decode

    cfg = _decode_cfg(a)
    if a.whole_log:
        cfg = dataclasses.replace(cfg, params=dataclasses.replace(cfg.params, segment="whole"))
    result = decode.run(a.inputs, cfg, a.out, a.metrics, track=not a.no_track, force=a.force, ray=a.ray)
    c = result.counts()
    if a.json:
        print(json.dumps({"counts": c, "out": str(a.out), "quality": f"{a.out}/quality.json",
                          "logs": [{k: r.get(k) for k in ("path", "status", "reasons", "warnings", "no_episode",
                                                          "incomplete") if r.get(k)} for r in result.reports]},
                         indent=2, default=str))
        return 0
    what = "segments" if cfg.params.segment == "whole" else "episodes"
    print(f"{c['logs']} logs: {c['accepted']} accepted, {c['warnings']} with warnings, {c['quarantined']} "
          f"quarantined -> {c['episodes']} {what} in {a.out} (report: {a.out}/quality.md)")
    for r in result.reports:
        if r["status"] == "quarantined":
            print(f"  quarantined {r['path']}: {'; '.join(r['reasons'])}")
        elif r.get("no_episode"):
            print(f"  no {what[:-1]} from {r['path']}: {r['no_episode']}")
        if r["status"] != "quarantined":
            for why in r.get("incomplete", []):  # a cut or unfinalised log: frames are missing
                print(f"  incomplete {r['path']}: {why}")
    return 0


def _cmd_report(a: argparse.Namespace) -> int:
    from pipeline.canbus.build import decode_context
    from pipeline.canbus.report import braking_report

    cfg = _decode_cfg(a)
    db, smap, _, _ = decode_context(cfg.dbc, cfg.signals)
    if a.plot:  # a PNG beside the log, never over it (or over the map or DBC)
        from pipeline.fileio import check_apart

        if a.plot.suffix.lower() != ".png":
            raise ValueError(f"--plot {a.plot}: not a .png path (the figure is a PNG)")
        check_apart(a.plot, [a.log, cfg.signals, cfg.dbc or smap.dbc_path], "--plot")
    rep = braking_report(a.log, db, smap, a.steering_ratio, a.wheelbase, a.mu, a.plot, cfg.params)
    if a.json:
        print(json.dumps(rep, indent=2, default=float))
        return 0 if rep["quality"]["status"] != "quarantined" else 1

    def num(x: float, spec: str, unit: str = "") -> str:
        return "n/a" if x != x else f"{x:{spec}}{unit}"

    q = rep["quality"]
    print(f"{rep['log']}: {q['status']}" + "".join(f"\n  ! {x}" for x in q["reasons"] + q["warnings"]))
    if rep["missing_channels"]:
        print(f"  not in the signal map: {', '.join(rep['missing_channels'])}")
    for ap in rep["applications"]:
        locks = ", ".join(f"{w}={num(t, '.2f', 's')}" for w, t in zip(("fl", "fr", "rl", "rr"),
                                                                    ap["lock_time_per_wheel_s"], strict=True))
        lock = {True: "YES", False: "no", None: "n/a"}[ap["lockup"]]
        eff = ap["stopping_efficiency"]
        print(f"stop {ap['index']}: v0 {ap['v0_kmh']:.1f} km/h, distance {ap['distance_m']:.2f} m in "
              f"{ap['stop_time_s']:.2f} s, deviation {num(ap['deviation_deg'], '.2f', ' deg')} "
              f"(lateral {num(ap['lateral_offset_m'], '.2f', ' m')}), lock-up {lock} ({locks})"
              + (f", efficiency {eff:.2f}" if eff == eff else "")
              + (f"  -> {ap['plot']}" if "plot" in ap else ""))
        why: dict[str, list[str]] = {}
        for metric, reason in ap["not_computed"].items():
            why.setdefault(reason, []).append(metric)
        for reason, metrics in why.items():
            print(f"  not computed: {', '.join(metrics)} ({reason})")
        if ap.get("plot_left_out"):
            print(f"  plot drawn without {', '.join(ap['plot_left_out'])} (not in this log)")
    if not rep["applications"] and q["status"] != "quarantined":
        print(f"no stop in this log: {q['no_episode']}" + ("; no plot written" if a.plot else ""))
    geo = rep["vehicle_params"]
    if geo["assumed"] and any(ap["deviation_deg"] == ap["deviation_deg"] for ap in rep["applications"]):
        print(f"note: deviation uses the {' and '.join(geo['assumed'])} of the {geo['source'][geo['assumed'][0]]}; "
              "give --steering-ratio/--wheelbase or vehicle_params in the signal map")
    if rep["partial_applications"]:
        print(f"{rep['partial_applications']} brake application(s) without standstill skipped")
    return 0 if q["status"] != "quarantined" else 1


def _cmd_evaluate(a: argparse.Namespace) -> int:
    from pipeline.stages import evaluate

    decision = evaluate.run(a.params, a.policy, a.out, a.metrics, a.paper_tables, a.dynamics, a.signals)
    if a.json:
        print(json.dumps(decision, indent=2, default=str))
        return 0
    print(decision["summary"])
    print(f"full results: {a.out}/in_distribution.md, {a.out}/out_of_distribution.md, {a.out}/bar.md, "
          f"{a.out}/promotion.md, {a.metrics}")
    return 0


def _cmd_pull(a: argparse.Namespace) -> int:
    from pipeline.deploy.anchor import loud_warnings
    from pipeline.deploy.pull import pull

    with loud_warnings("reinvbc pull"):
        m = pull(a.out, None if a.version is not None else a.alias, a.version, a.decoded, a.signals, a.states,
                 a.unverified, a.force)
    p = m["provenance"]
    print(f"{p['registered_model']} version {p['version']} ({', '.join(p['aliases']) or 'no alias'}; promotion: "
          f"{p['promotion'] or 'never evaluated'}) -> {a.out}: {m['parameters']} parameters; " + "; ".join(
              f"{v['runtime']} equals torch on {v['n_states']} recorded states (max logit diff "
              f"{v['max_logit_diff']:.1e})" for v in m["verification"]))
    return 0


def _mode(mode: str) -> str:
    """A watchdog mode as printed: ``active`` (the policy commands) or ``safe mode``."""
    return mode.replace("_", " ")


def _events(events: list[dict], most: int = 10) -> list[str]:
    """The controller's mode changes as lines (the first ``most``; the rest counted)."""
    out = [f"  t={e['t']:.2f} s -> {_mode(e['mode'])}: {'; '.join(e['reasons'])}" for e in events[:most]]
    return out + ([f"  ... {len(events) - most} more mode changes (--json, or the --log's events file)"]
                  if len(events) > most else [])


def control_summary(s: dict, where: str, log: str | None = None) -> str:
    """``reinvbc control``'s closing summary (``OnboardController.close()``'s dict) as a few lines."""
    from pipeline.contract import DT_CONTROL

    b = s["bundle"]
    lines = [f"{where}: {s['cycles']} cycles ({s['cycles'] * DT_CONTROL:.2f} s), {s['frames_received']} frames "
             f"received; policy active {s['active_cycles']} cycles, safe mode {s['safe_mode_cycles']} cycles"
             + (f"; cycle time p50/p99 {s['latency_p50_ms']:.2f}/{s['latency_p99_ms']:.2f} ms"
                if s["latency_p50_ms"] is not None else "")]
    if not s["frames_received"]:
        lines.append("  no frame arrived: the controller stayed in the safe mode (the HCU brakes with its own ABS); "
                     "is anything sending the sensor frames on this bus?")
    lines += _events(s["events"])
    lines.append(f"  bundle: {b['registered']}" if b["registered"] else f"  bundle UNVERIFIED: {b['unverified']}")
    if log:
        lines.append(f"  log: {log} (+ {log}.events.json)")
    return "\n".join(lines)


def _cmd_control(a: argparse.Namespace) -> int:
    from pipeline.deploy.anchor import loud_warnings
    from pipeline.deploy.bus import open_bus
    from pipeline.deploy.onboard import OnboardController

    bus = open_bus(a.interface, a.channel)
    where = f"{a.interface}:{a.channel}"
    try:
        with loud_warnings("reinvbc control"):
            ctl = OnboardController(a.bundle, bus, a.runtime, a.log, a.recover_cycles, unverified=a.unverified)
        print(f"reinvbc control: listening on {where}, waiting for sensor frames (the safe mode until they come; "
              f"{f'{a.duration:g} s' if a.duration is not None else 'Ctrl-C stops'})...", file=sys.stderr, flush=True)
        try:
            ctl.run(a.duration)
        except KeyboardInterrupt:
            pass
        finally:
            summary = ctl.close()
    finally:
        bus.shutdown()
    print(json.dumps(summary, indent=2) if a.json else control_summary(summary, where, a.log))
    return 0


def _cmd_sil(a: argparse.Namespace) -> int:
    from pipeline.deploy.anchor import loud_warnings
    from pipeline.deploy.sil import Fault, run_sil
    from pipeline.sim.campaign import TRACKS
    from pipeline.sim.scenarios import make_episode

    spec = make_episode(a.scenario, a.speed, TRACKS[a.track], seed=a.seed)
    with loud_warnings("reinvbc sil"):
        res = run_sil(a.bundle, spec, tuple(Fault.parse(f) for f in a.fault), a.runtime, a.log, a.realtime,
                      unverified=a.unverified)
    m, c = res["metrics"], res["controller"]
    if a.json:
        print(json.dumps({"metrics": m, "controller": c, **{k: res[k] for k in (
            "hcu_safe_mode_s", "hcu_safe_mode_from_s", "ends_in_safe_mode")}}, indent=2, default=float))
        return 0
    print(f"{a.scenario} at {spec.v0_kmh:g} km/h over the bus: {m['distance_m']:.2f} m, deviation "
          f"{m['deviation_deg']:.2f} deg, lock-up {'yes' if m['lockup'] else 'no'}; policy active "
          f"{c['active_cycles']} / safe mode {c['safe_mode_cycles']} cycles, cycle p50/p99 {c['latency_p50_ms']:.2f}/"
          f"{c['latency_p99_ms']:.2f} ms; the HCU braked with its ABS for {res['hcu_safe_mode_s']:.2f} s")
    print("\n".join(_events(c["events"], most=len(c["events"]))))
    return 0


def _cmd_readme(a: argparse.Namespace) -> int:
    from pipeline.readme import documents, refresh

    for doc, src in refresh(documents(a.readme), a.root):
        print(f"{doc}: refreshed {src}")
    return 0


def _cmd_iterate(a: argparse.Namespace) -> int:
    from pipeline.evaluate.iteration import add_campaign

    dest = add_campaign(a.campaign, a.raw, a.params, a.name, dvc=not a.no_dvc)
    print(f"added {dest} (decode.extra_campaigns in {a.params}); `dvc repro` now decodes it with the base "
          "campaign and retrains the dynamics model and the policy")
    return 0


def _training_args(p: argparse.ArgumentParser, out: str, what: str, metrics: str) -> None:
    """The arguments every training stage takes: params file, decoded dataset, output folder, metrics file."""
    p.add_argument("--params", default="params.yaml", help="parameter file (default: %(default)s)")
    p.add_argument("--decoded", default="data/decoded", help="decoded dataset (default: %(default)s)")
    p.add_argument("--out", default=out, help=f"{what} (default: %(default)s)")
    p.add_argument("--metrics", default=metrics, help="DVC metrics file (default: %(default)s)")


def _cmd_train_policy(a: argparse.Namespace) -> int:
    from pipeline.stages import train_policy

    result = train_policy.run(a.params, a.decoded, a.dynamics, a.out, a.metrics, ray=a.ray)
    if a.json:
        print(json.dumps(result, indent=2))
        return 0
    from pipeline.policy.verdict import verdict

    print(verdict(result, str(a.out), str(a.metrics), train_policy.REGISTERED_MODEL))
    return 0


def _cmd_train_dynamics(a: argparse.Namespace) -> int:
    from pipeline.stages import train_dynamics

    results = train_dynamics.run(a.params, a.decoded, a.out, a.metrics)
    if a.json:
        print(json.dumps(results, indent=2))
        return 0
    print(train_dynamics.comparison_table(results).rstrip())
    print(f"full results: {a.out}/validation.md, {a.out}/validation.json, {a.out}/horizon_errors.csv, {a.metrics}")
    return 0


def _cmd_graph(a: argparse.Namespace) -> int:
    from pipeline.dynamics.graph import draw, topological_order

    draw(str(a.out))
    for n in topological_order():
        print(f"{n.name:9s} predicts {', '.join(n.predicts)}\n          history: {', '.join(n.history)}\n"
              f"          t+1: {', '.join(n.next_inputs)}{' + valve codes' if n.action else ''}")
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
    if a.policy:
        from pipeline.policy import checkpoint
        from pipeline.policy.act import PolicyController

        controller, a.controller = PolicyController(checkpoint.load(a.policy)), f"policy {a.policy}"
    else:
        controller = make_controller(a.controller)
    if a.log and (a.log.exists() or Path(f"{a.log}.json").exists()):  # a recorded log is never overwritten
        raise ValueError(f"{a.log} (or its run sheet {a.log}.json) exists: refusing to overwrite it; give a new name")
    trace = run_episodes([spec], controller)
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

    from pipeline.profiles import active_profile, apply_profile, base_params, check_all, restore_default, use_profile

    if a.check:
        print("\n".join(f"{path}: valid" for path in check_all(a.base)))
        return 0
    if a.status:
        name = active_profile(a.base)
        print(f"profile {name!r} in force in {a.base}" + ("" if name == "default" else
              "; `reinvbc params --use default` (or any `make repro`) puts your own file back"))
        return 0
    if a.write is not None and a.write.resolve() == Path(a.base).resolve():
        a.use = a.profile  # the base file itself: put the profile in force, the user's own file kept
    if a.use is not None:
        print(restore_default(a.base, a.force) if a.use == "default" else use_profile(a.use, a.base))
        return 0
    merged = apply_profile(base_params(a.base), a.profile)
    text = f"# params.yaml for profile {a.profile!r} (written by `reinvbc params`)\n" + yaml.safe_dump(
        merged, sort_keys=False)
    if a.write:
        from pipeline.fileio import write_text

        write_text(a.write, text)
    else:
        sys.stdout.write(text)
    return 0


def _decode_options(p: argparse.ArgumentParser, what: str = "logs") -> None:
    """The decode settings ``decode`` and ``report`` share; ``what``: ``logs`` (many: --workers too) or one."""
    p.add_argument("--signals", help="signal map YAML; names the DBC (default: the params' decode.signals, else "
                   f"{IMPLICIT_PATHS['--signals']})")
    p.add_argument("--dbc", help="DBC file (default: the one the signal map names)")
    p.add_argument("--params", help="take the decode settings (gates, segmentation, signal map) from this "
                   "params.yaml (default: the built-in ones)")
    if what == "logs":
        p.add_argument("--workers", type=int, help="logs decoded in parallel (default: 2)")
        p.add_argument("--ray", metavar="ADDRESS", help="fan the logs out on the Ray cluster at ADDRESS (host:port "
                       "of `ray start --head`, or auto) instead of --workers; the same files byte for byte "
                       "(default: $REINVBC_RAY_ADDRESS, else this machine)")


def _unverified_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--unverified", action="store_true", help=f"{what} (no registry at hand, a version gone, a "
                   "hash that differs), with a warning; refused without it")


def _json_option(p: argparse.ArgumentParser, what: str = "the results") -> None:
    p.add_argument("--json", action="store_true", help=f"print {what} as JSON instead of the short summary")


def _add(sub, name: str, description: str | None = None) -> argparse.ArgumentParser:
    """Subcommand ``name`` (its one-line help in :data:`COMMANDS`, the first line of its --help when
    ``description`` is not given)."""
    short = SHORT_HELP[name]  # a command missing from COMMANDS is a KeyError here, not a command nobody sees
    return sub.add_parser(name, prog=f"reinvbc {name}", description=description or f"{short[0].upper()}{short[1:]}.")


def _path_defaults(p: argparse.ArgumentParser) -> dict[str, tuple[str, str]]:
    """``dest -> (option, default)`` for every option of ``p`` whose default is a relative file or folder path
    (``data/decoded``, ``params.yaml``): what a command run outside the project root resolves elsewhere."""
    out = {}
    for act in p._actions:  # noqa: SLF001  (argparse has no public walk of a parser's actions)
        d = act.default
        pathlike = isinstance(d, str | Path) and ("/" in str(d) or bool(Path(d).suffix))
        if act.option_strings and pathlike and not Path(d).is_absolute():
            out[act.dest] = (act.option_strings[-1], str(d))
    if "signals" in {a.dest for a in p._actions} and "signals" not in out:  # noqa: SLF001
        out["signals"] = ("--signals", IMPLICIT_PATHS["--signals"])
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="reinvbc", usage="reinvbc [-h] COMMAND [options]", description=description(),
                                epilog="`reinvbc COMMAND --help` describes a command and its options.",
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", help=argparse.SUPPRESS)

    c = _add(sub, "collect", "Simulate the campaign of params.yaml:collect on the test car and write raw CAN logs "
             "with run sheets to OUT/<campaign>/ (atomically: a crash leaves the old folder). Prints the campaign's "
             "means per controller and surface.")
    c.add_argument("--params", default="params.yaml", help="parameter file (default: %(default)s)")
    c.add_argument("--out", default="data/raw", help="root of raw campaigns (default: %(default)s)")
    c.add_argument("--signals", default="data/dbc/signals.yaml",
                   help="signal map; names the DBC (default: %(default)s)")
    c.add_argument("--metrics", default="metrics/collect.json", help="DVC metrics file (default: %(default)s)")
    _json_option(c, "the campaign metrics")
    c.set_defaults(func=_cmd_collect)

    d = _add(sub, "decode", "Decode every log given (files or folders, recursively; .blf .asc .log .trc .csv "
             ".mf4, optionally .gz) through the DBC and signal map onto the 50 Hz grid of the data contract. Writes "
             "OUT/episodes/*.parquet, OUT/manifest.parquet and a quality report (OUT/quality.json, OUT/quality.md). "
             "Quarantined logs produce no Parquet; the run fails only when no log is usable (or any is quarantined, "
             "with --strict).")
    d.add_argument("inputs", nargs="+", help="log files or folders")
    d.add_argument("--out", required=True, help="dataset folder (replaced atomically; never an input, nor a "
                   "folder that is not a decoded dataset unless --force)")
    d.add_argument("--force", action="store_true", help="replace --out even if it is not a decoded dataset")
    _decode_options(d)
    d.add_argument("--strict", action="store_true", help="fail if any log is quarantined")
    d.add_argument("--metrics", help="also write the summary counts here (DVC metrics)")
    d.add_argument("--no-track", action="store_true", help="do not log an MLflow run")
    d.add_argument("--whole-log", action="store_true", help="keep each log whole, as gap-free segments on the "
                   "50 Hz grid, instead of cutting brake applications (decode.segment: whole; f_brake optional)")
    _json_option(d, "the counts and each log's status")
    d.set_defaults(func=_cmd_decode)

    r = _add(sub, "report", "Decode one log and print, per brake application to standstill: braking distance, "
             "deviation, lock-up per wheel, stopping efficiency (with --mu or a run sheet); --plot writes the "
             "paper-style speed curves. Needs v and f_brake; a metric or trace whose channel the car does not log "
             "(yaw_rate, steer, wheel speeds, pressures) is left out and named.")
    r.add_argument("log", help="a CAN log")
    _decode_options(r, "one log")
    r.add_argument("--mu", type=float, help="peak friction of the surface, for stopping efficiency")
    r.add_argument("--steering-ratio", type=float, help="steering ratio N_s (steering-wheel / road-wheel angle), for "
                   "the deviation (default: the signal map's vehicle_params, else the test car's)")
    r.add_argument("--wheelbase", type=float, help="wheelbase in m, for the deviation (default: the signal map's "
                   "vehicle_params, else the test car's)")
    r.add_argument("--plot", type=Path, help="PNG path (one per stop: NAME_<i>.png when several)")
    _json_option(r, "the full report (every metric, the quality verdict, the vehicle parameters used)")
    r.set_defaults(func=_cmd_report)

    t = _add(sub, "train-dynamics", "Train the causal-graph GRU dynamics model on the decoded dataset (train "
             "split), the MLP-ensemble and one-step-GRU baselines, and validate all three by full-episode roll-outs "
             "on the validation split. Prints the comparison table.")
    _training_args(t, "data/dynamics", "model folder", "metrics/dynamics.json")
    _json_option(t, "every validation metric of every model")
    t.set_defaults(func=_cmd_train_dynamics)

    tp = _add(sub, "train-policy", "Discrete soft actor-critic (4 valve codes x 4 wheels) trained inside the learned "
              "dynamics model from h-step windows of the dataset, with speed augmentation (paper Algorithm 1). "
              "Every policy.eval_every iterations the current policy brakes the simulated test car on the three "
              "in-distribution scenarios; the best policy by that check and by model return are both kept "
              "(policy.output picks the one written to --out). Logs learning curves to MLflow and registers the "
              "policy as a new version of the model 'reinvbc-policy'. Prints the selected policy against abs.")
    _training_args(tp, "data/policy", "policy folder", "metrics/policy.json")
    tp.add_argument("--dynamics", default="data/dynamics", help="dynamics model folder (default: %(default)s)")
    tp.add_argument("--ray", metavar="ADDRESS", help="train the seeds on the Ray cluster at ADDRESS, one task (and "
                    "one MLflow child run) each (default: $REINVBC_RAY_ADDRESS, else one after the other here)")
    _json_option(tp, "every check value (all controllers, simulator and model)")
    tp.set_defaults(func=_cmd_train_policy)

    ev = _add(sub, "evaluate", "Brake the simulated test car with the policy of --policy, the production-style "
              "abs, the rule policy and no control: in-distribution (40 km/h, three straights) and "
              "out-of-distribution (the paper's 7 scenarios at their speeds), evaluate.repetitions noise seeds each. "
              "Writes the paper-layout tables (with the paper's figures in labelled columns when --paper-tables is "
              "given), aliases the policy version 'challenger', and 'champion' only if it passes the safety gates "
              "(no lock-up, deviation <= evaluate.max_deviation_deg everywhere) and its OOD mean stopping "
              "efficiency is not below the champion's.")
    ev.add_argument("--params", default="params.yaml", help="parameter file (default: %(default)s)")
    ev.add_argument("--policy", default="data/policy", help="policy folder (default: %(default)s)")
    ev.add_argument("--out", default="data/eval", help="results folder: tables, plots, campaign, promotion "
                    "(default: %(default)s)")
    ev.add_argument("--metrics", default="metrics/evaluate.json", help="DVC metrics file (default: %(default)s)")
    ev.add_argument("--paper-tables", default="../shared/reference/paper-tables.csv",
                    help="the paper's figures as CSV, shown beside ours (default: %(default)s; skipped if absent)")
    ev.add_argument("--dynamics", default="data/dynamics", help="dynamics model, for the model-vs-car gap "
                    "(default: %(default)s)")
    ev.add_argument("--signals", default="data/dbc/signals.yaml", help="signal map (names the DBC) for the "
                    "evaluation campaign's CAN logs (default: %(default)s)")
    _json_option(ev, "the promotion decision")
    ev.set_defaults(func=_cmd_evaluate)

    it = _add(sub, "iterate", "Copy the policy's evaluation runs (raw CAN logs + run sheets written by the evaluate "
              "stage) into data/raw/<name>, put them under DVC (dvc add) and switch them on in params.yaml "
              "(decode.extra_campaigns), so that the next `dvc repro` decodes them with the base campaign and "
              "trains the next dynamics model and policy on both.")
    it.add_argument("--campaign", default="data/eval/campaign", help="evaluation campaign (default: %(default)s)")
    it.add_argument("--raw", default="data/raw", help="raw-log root (default: %(default)s)")
    it.add_argument("--params", default="params.yaml", help="params file to switch (default: %(default)s)")
    it.add_argument("--name", help="campaign folder name (default: the campaign's own, policy_v<version>)")
    it.add_argument("--no-dvc", action="store_true", help="copy and switch only; do not run `dvc add`")
    it.set_defaults(func=_cmd_iterate)

    pu = _add(sub, "pull", "Fetch reinvbc-policy from the MLflow registry (by alias, default champion, or version), "
              "export it to TorchScript and ONNX, check both against the torch policy on recorded states from the "
              "decoded dataset, and write the bundle (exports, normalisation, DBC and signal map with SHA-256, "
              "provenance). Nothing is written if an export disagrees. Only a version that passed `reinvbc "
              "evaluate`'s promotion (tag promotion=champion) is pulled without --force; when the alias or version "
              "is missing, the error lists the aliases and versions there are.")
    pu.add_argument("--alias", default="champion", help="registry alias (default: %(default)s)")
    pu.add_argument("--version", type=int, help="registry version number (instead of --alias)")
    pu.add_argument("--out", required=True, help="bundle folder to write")
    pu.add_argument("--decoded", default="data/decoded", help="recorded states to verify on (default: %(default)s)")
    pu.add_argument("--signals", default="data/dbc/signals.yaml", help="signal map + DBC for the bundle "
                    "(default: %(default)s)")
    pu.add_argument("--states", type=int, default=4096, help="states to verify on (default: %(default)s)")
    pu.add_argument("--force", action="store_true", help="pull a version that did not pass promotion (a challenger, "
                    "or never evaluated), with a warning naming why; refused without it")
    _unverified_option(pu, "bundle weights that cannot be checked against the hashes recorded at registration")
    pu.set_defaults(func=_cmd_pull)

    co = _add(sub, "control", "Receive the sensor frames, keep the h-step state on the 50 Hz grid, run the policy "
              "and send HCU_VALVE_CMD (counter + checksum) every 20 ms; watchdog to the safe mode (code 3 + Mode 2: "
              "the HCU's ABS) on stale signals, bad frames, invalid output or overrun, and until the first complete "
              "set of sensor frames. Linux virtual CAN: sudo modprobe vcan && sudo ip link add dev vcan0 type vcan "
              "&& sudo ip link set up vcan0, then --interface socketcan --channel vcan0; without a CAN device: "
              "--interface virtual.")
    co.add_argument("--bundle", required=True, help="bundle folder (from `reinvbc pull`)")
    co.add_argument("--interface", default="socketcan", help="python-can interface: socketcan, virtual, pcan, "
                    "kvaser, vector, ... (default: %(default)s)")
    co.add_argument("--channel", default="vcan0", help="bus channel (default: %(default)s)")
    co.add_argument("--runtime", default="onnx", choices=["onnx", "torchscript"], help="which export of the bundle "
                    "runs the policy (default: %(default)s)")
    co.add_argument("--log", help="BLF log of everything received and sent (+ <log>.events.json)")
    co.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    co.add_argument("--recover-cycles", type=int, help="good cycles before leaving the safe mode (default: h, "
                    "the bundle's window length: the policy resumes on fresh samples only)")
    _unverified_option(co, "run a bundle that cannot be traced to its registered version")
    _json_option(co, "the summary (cycles per mode, mode changes, latency)")
    co.set_defaults(func=_cmd_control)

    si = _add(sub, "sil", "One braking run: the simulator publishes its sensor frames on a python-can virtual bus "
              "and plays the HCU, the bundle's onboard controller answers over the bus (the HCU brakes with its own "
              "ABS while the controller is in the safe mode). Faults: kind[:start[:end[:MSG+MSG]]] with kind drop, "
              "checksum, nan, silence, controller_dead, overrun (e.g. --fault drop:0.5:inf:WHEEL_SPEED_FRONT).")
    si.add_argument("--bundle", required=True, help="bundle folder (from `reinvbc pull`)")
    si.add_argument("--scenario", default="high_adhesion_straight", choices=sorted(SCENARIO_NAMES),
                    metavar="SCENARIO", help=f"catalogue scenario: {SCENARIOS_HELP} (default: %(default)s)")
    si.add_argument("--speed", type=float, default=40.0, help="braking speed, km/h (default: %(default)s)")
    si.add_argument("--track", default="test_track", choices=sorted(TRACK_NAMES),
                    help="the surfaces' friction: the test track's or the HIL rig's (default: %(default)s)")
    si.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default: %(default)s)")
    si.add_argument("--fault", action="append", default=[], help="inject a fault, kind[:start_s[:end_s[:MSG+MSG]]] "
                    "(repeatable)")
    si.add_argument("--runtime", default="onnx", choices=["onnx", "torchscript"], help="which export of the bundle "
                    "runs the policy (default: %(default)s)")
    si.add_argument("--realtime", action="store_true", help="controller in its own thread on the wall clock")
    si.add_argument("--log", help="the controller's BLF log (+ <log>.events.json)")
    _unverified_option(si, "run a bundle that cannot be traced to its registered version")
    _json_option(si, "the metrics and the controller's summary")
    si.set_defaults(func=_cmd_sil)

    rd = _add(sub, "readme", "Replace every <!-- generated:FILE --> ... <!-- /generated --> block of the README and of "
              "the docs/*.md beside it by FILE's current text (the tables the stages wrote); nothing is written "
              "if a FILE is missing.")
    rd.add_argument("--readme", default="README.md", help="the README to refresh, with the docs/*.md beside it "
                    "(default: %(default)s)")
    rd.add_argument("--root", default=".", help="where the FILE paths start (default: %(default)s)")
    rd.set_defaults(func=_cmd_readme)

    gr = _add(sub, "graph", "Draw the causal graph of the dynamics model (the four modules, which channels each "
              "predicts at t+1 from which parents) as a PNG, and print each module's history and t+1 inputs.")
    gr.add_argument("--out", type=Path, default=Path("docs/causal_graph.png"), help="PNG path (default: "
                    "%(default)s)")
    gr.set_defaults(func=_cmd_graph)

    ui.add_options(_add(sub, "ui", ui.DESCRIPTION)).set_defaults(func=ui.serve)
    server.add_options(_add(sub, "server", server.DESCRIPTION)).set_defaults(func=server.serve)

    s = _add(sub, "simulate", "Simulate one emergency stop and print its braking metrics (distance, deviation, "
             "lock-up, stopping efficiency).")
    s.add_argument("--scenario", required=True, choices=sorted(SCENARIO_NAMES), metavar="SCENARIO",
                   help=f"catalogue scenario: {SCENARIOS_HELP}")
    s.add_argument("--speed", type=float, default=None, help="braking speed km/h (default: the paper's OOD speed)")
    s.add_argument("--controller", default="abs", choices=sorted(CONTROLLER_NAMES), help="simulator controller "
                   "(default: %(default)s)")
    s.add_argument("--policy", type=Path, help="brake with this policy folder (policy.pt + config.json: data/policy, "
                   "or bench/sac_reference.py --out DIR's DIR/policy) instead of --controller")
    s.add_argument("--track", default="test_track", choices=sorted(TRACK_NAMES),
                   help="the surfaces' friction: the test track's or the HIL rig's (default: %(default)s)")
    s.add_argument("--seed", type=int, default=0, help="sensor-noise and random-controller seed")
    s.add_argument("--log", type=Path, help="also write the run as a CAN log (.blf/.asc/.log/.trc/.csv)")
    s.add_argument("--signals", default="data/dbc/signals.yaml", help="signal map for --log (default: %(default)s)")
    s.add_argument("--plot", type=Path, help="also write a PNG of speeds, slips, pressures and valve codes")
    s.add_argument("--json", action="store_true", help="print metrics as JSON")
    s.set_defaults(func=_cmd_simulate)

    pr = _add(sub, "params", "A profile (profiles/NAME.yaml) overlays the keys it changes on params.yaml. "
              "--use NAME puts it in force for `dvc repro`: params.yaml is rewritten, your own file kept byte for "
              "byte (comments included) in .reinvbc/params.yaml; --use default puts it back, and refuses if "
              "params.yaml was edited meanwhile. `make repro PROFILE=NAME` does both around its run. Without --use, "
              "prints the merged parameters (or --write them).")
    pr.add_argument("--profile", default="default", help="profile to print or --write: default | tiny | paper")
    pr.add_argument("--use", metavar="PROFILE", help="put PROFILE in force in --base (default: take a profile "
                    "back, your own file as it was)")
    pr.add_argument("--force", action="store_true", help="with --use default: put your own file back even though "
                    "params.yaml was edited while the profile was in force (the edited one is kept in .reinvbc/)")
    pr.add_argument("--status", action="store_true", help="print the profile in force")
    pr.add_argument("--base", default="params.yaml", help="the base parameter file (default: %(default)s)")
    pr.add_argument("--write", type=Path, help="write the merged parameters here instead of printing (the --base "
                    "file itself: as --use)")
    pr.add_argument("--check", action="store_true", help="validate the base file and every profile over it (types, "
                    "ranges, keys; one line per problem) and write nothing")
    pr.set_defaults(func=_cmd_params)
    for sp in sub.choices.values():
        sp.set_defaults(_paths=_path_defaults(sp))
    return p


def _names(message: str, path: str) -> bool:
    """Whether ``message`` names the relative ``path`` itself (or a file under it), not a path ending in it."""
    return re.search(rf"(?<![\w/.-]){re.escape(path)}(?![\w.-])", message) is not None


def path_hint(args: argparse.Namespace, message: str, cwd: Path | None = None) -> str:
    """How to fix an error that names a relative default path the user did not give and that is not under
    ``cwd`` (the current folder): pass the option, or run from the project root. ``""`` when none applies."""
    cwd = cwd or Path.cwd()
    opts = [f"{opt} (default {default})" for dest, (opt, default) in getattr(args, "_paths", {}).items()
            if getattr(args, dest, None) in (None, default, Path(default)) and _names(message, default)
            and not (cwd / default).exists()]
    if not opts:
        return ""
    root = f" ({ROOT})" if (ROOT / "dvc.yaml").is_file() and cwd.resolve() != ROOT else ""
    return (f" — a default path, relative to the current folder {cwd}: pass {', '.join(opts)} with a path, or run "
            f"from the project root{root}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (OSError, ValueError, KeyError) as exc:
        print(f"reinvbc {args.command}: error: {exc}{path_hint(args, str(exc))}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
