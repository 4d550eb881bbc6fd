"""Many logs and many tasks on a real Ray cluster (a head and a worker node started by ``ray start``,
``tests/team/conftest.py``): results in the items' order from both nodes, a task that raises or loses its worker
in its place, and ``reinvbc decode --ray`` writing the same dataset byte for byte as one process, with a failed
log quarantined and the others kept."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT, SIGNALS, run_ok

pytestmark = pytest.mark.slow

HERE = Path(__file__).parent


def _result(out: str):
    """The ``RESULT <json>`` line of a command's output (Ray writes its own lines around it)."""
    (line,) = [x for x in out.splitlines() if x.startswith("RESULT ")]
    return json.loads(line.removeprefix("RESULT "))


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_fan_out_keeps_the_order_uses_both_nodes_and_keeps_a_failure_in_its_place(ray_cluster):
    address, prefix, env = ray_cluster
    out = run_ok([*prefix, sys.executable, str(HERE / "ray_tasks.py"), address], ROOT, env)
    res = _result(out)
    assert res[0][0] == 2.0 and [r[0] for r in res[3:]] == [float(k) for k in range(3, 11)]
    assert res[1] == {"failed": "ValueError: math domain error"}
    assert "failed" in res[2] and "Worker" in res[2]["failed"]  # its worker died: the others went on
    assert len({r[1] for r in res if isinstance(r, list)}) == 2  # a real cluster: both nodes ran tasks


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Six simulated braking runs as CAN logs, and one file that is not a log."""
    from pipeline.cli import main

    raw = tmp_path_factory.mktemp("ray_raw") / "campaign"
    runs = [("high_adhesion_straight", "rule"), ("low_adhesion_straight", "abs"), ("split_friction_straight", "rule"),
            ("high_adhesion_straight", "random"), ("low_adhesion_straight", "rule"), ("split_friction_straight", "abs")]
    for i, (scenario, controller) in enumerate(runs):
        assert main(["simulate", "--scenario", scenario, "--speed", "40", "--seed", str(i), "--controller",
                     controller, "--log", str(raw / f"{controller}_{i}.blf"), "--signals", str(SIGNALS)]) == 0
    (raw / "junk.blf").write_bytes(bytes(range(256)) * 20)
    return raw


def test_decode_on_ray_writes_the_same_dataset_byte_for_byte(ray_cluster, logs, tmp_path):
    address, prefix, env = ray_cluster
    decode = ["reinvbc", "decode", str(logs), "--signals", str(SIGNALS), "--no-track"]
    run_ok([*decode, "--out", str(tmp_path / "here"), "--workers", "1"], ROOT, env)
    out = run_ok([*prefix, *decode, "--out", str(tmp_path / "ray"), "--ray", address], ROOT, env)
    assert "7 logs: 6 accepted" in out and "1 quarantined" in out
    here, there = _tree(tmp_path / "here"), _tree(tmp_path / "ray")
    assert len(here) == 6 + 3 and here.keys() == there.keys()  # 6 episodes, manifest, quality.json, quality.md
    assert all(here[k] == there[k] for k in here)


def test_a_log_whose_task_fails_is_quarantined_and_the_others_are_kept(ray_cluster, logs, tmp_path):
    address, prefix, env = ray_cluster
    script = ("import json, sys; from pathlib import Path; from pipeline.canbus.build import build_dataset; "
              "raw = Path(sys.argv[1]); logs = sorted(raw.glob('*_*.blf')) + [raw / 'gone.blf']; "
              "r = build_dataset(logs, sys.argv[2], sys.argv[3], root=raw, progress=False, ray=sys.argv[4]); "
              "print('RESULT', json.dumps([r.counts(), [[x['path'], x['status'], x['reasons']] for x in r.reports]]))")
    out = run_ok([*prefix, sys.executable, "-c", script, str(logs), str(tmp_path / "ds"), str(SIGNALS), address],
                 ROOT, env)
    counts, reports = _result(out)
    assert counts["logs"] == 7 and counts["accepted"] == 6 and counts["episodes"] == 6
    assert reports[-1][:2] == ["gone.blf", "quarantined"]
    assert reports[-1][2][0].startswith("decoding failed: FileNotFoundError")


SEED_PARAMS = {
    "dynamics": {"hidden": 16, "fc": [16], "epochs": 2, "m": 3, "eval_every": 1, "baselines": False, "plots": 1,
                 "threads": 1, "device": "cpu"},
    "policy": {"seeds": [3, 4], "envs": 8, "iterations": 40, "warmup_iterations": 10, "eval_every": 20, "h_max": 30,
               "buffer": 2048, "hidden": [16, 16], "batch": 16, "check_seeds": [1], "threads": 1, "device": "cpu"},
}


@pytest.fixture(scope="module")
def trained_dynamics(dataset, episodes, tmp_path_factory):
    """A tiny dynamics model trained on the tiny test dataset, and its params file."""
    import os

    import yaml

    from pipeline.stages import train_dynamics

    home = tmp_path_factory.mktemp("seeds")
    params = home / "params.yaml"
    params.write_text("# params.yaml for profile 'tiny'\n" + yaml.safe_dump(SEED_PARAMS))
    old = os.environ.get("REINVBC_HOME")
    os.environ["REINVBC_HOME"] = str(home / "dyn_store")
    try:
        train_dynamics.run(params, dataset, home / "dynamics", home / "dynamics.json")
    finally:
        if old is None:
            os.environ.pop("REINVBC_HOME", None)
        else:
            os.environ["REINVBC_HOME"] = old
    return home, params, dataset


def test_seeds_on_ray_give_the_same_policy_with_a_child_run_each(ray_cluster, trained_dynamics):
    import mlflow

    from pipeline import tracking

    address, prefix, env = ray_cluster
    home, params, dataset = trained_dynamics
    outs = {}
    for how, extra, pre in (("here", [], []), ("ray", ["--ray", address], prefix)):
        store = home / f"store_{how}"
        store.mkdir()
        outs[how] = home / f"policy_{how}"
        run_ok([*pre, "reinvbc", "train-policy", "--params", str(params), "--decoded", str(dataset), "--dynamics",
                str(home / "dynamics"), "--out", str(outs[how]), "--metrics", str(home / f"{how}.json"), *extra],
               ROOT, {**env, "REINVBC_HOME": str(store)}, timeout=1200)
    here, there = _tree(outs["here"]), _tree(outs["ray"])
    assert here.keys() == there.keys() and "policy.pt" in here
    assert all(here[k] == there[k] for k in here if not k.endswith(".png")), \
        [k for k in here if here[k] != there[k]]  # the same seeds give the same policy, curves and checks

    tracking.configure(home / "store_ray")
    runs = mlflow.search_runs(experiment_names=[tracking.EXPERIMENT], output_format="list")
    (parent,) = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id]
    assert sorted(r.data.tags["seed"] for r in children) == ["3", "4"]
    assert all(r.info.status == "FINISHED" and r.data.metrics for r in children)
    assert all(r.data.tags["reinvbc.pid"] != parent.data.tags["reinvbc.pid"] for r in children)  # Ray's workers


def test_a_search_over_sac_settings_runs_on_the_cluster_and_logs_each_trial(ray_cluster, trained_dynamics, tmp_path):
    import mlflow

    from pipeline import tracking
    from pipeline.policy.search import EXPERIMENT

    address, prefix, env = ray_cluster
    home, params, dataset = trained_dynamics
    script = ("import json, sys; from pipeline.policy.search import search; "
              "t = search(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5], "
              "space={'lr': [3e-4, 1e-3]}, iterations=40, eval_every=20); "
              "print('RESULT', json.dumps([t['config/lr'].tolist(), t['sim_bar'].tolist()]))")
    store = tmp_path / "store"
    out = run_ok([*prefix, sys.executable, "-c", script, address, str(tmp_path / "tune"), str(params), str(dataset),
                  str(home / "dynamics")], ROOT, {**env, "REINVBC_HOME": str(store)}, timeout=1200)
    lrs, bars = _result(out)
    assert sorted(lrs) == [3e-4, 1e-3] and bars == sorted(bars)  # both trials, best first
    tracking.configure_experiment(EXPERIMENT, store)
    runs = mlflow.search_runs(experiment_names=[EXPERIMENT], output_format="list")
    assert sorted(float(r.data.params["lr"]) for r in runs) == [3e-4, 1e-3]
    assert all(r.info.status == "FINISHED" and "sim_bar" in r.data.metrics for r in runs)
