"""Hostile ``params.yaml`` and profiles: every bad value, key or YAML syntax error is one line naming the file, the
key path, the value and what is allowed, raised when the file is read, so no stage does any work (and no earlier
output is touched) before it is refused."""

from __future__ import annotations

import copy
import shutil

import pytest
import yaml

from pipeline.cli import main
from pipeline.config import check_params, collect_config, load_params
from pipeline.profiles import apply_profile, check_all
from tests.conftest import ROOT

BASE = yaml.safe_load((ROOT / "params.yaml").read_text())


def _with(edit: dict) -> dict:
    """The real params.yaml with ``{"section.key": value}`` replaced (``section.key`` absent: added)."""
    doc = copy.deepcopy(BASE)
    for path, value in edit.items():
        *outer, key = path.split(".")
        node = doc
        for k in outer:
            node = node.setdefault(k, {})
        node[key] = value
    return doc


# every case the issue names, then the other ranges and choices of the file; (edit, the one line after "FILE: ")
VALUES = [
    ({"dynamics.epochs": "three"}, "dynamics.epochs = 'three': must be an integer >= 1"),
    ({"dynamics.epochs": 2.5}, "dynamics.epochs = 2.5: must be an integer >= 1"),
    ({"dynamics.batch": 0}, "dynamics.batch = 0: must be an integer >= 1"),  # was a ZeroDivisionError
    ({"policy.batch": 0}, "policy.batch = 0: must be an integer >= 1"),
    ({"dynamics.device": "tpu"}, "dynamics.device = 'tpu': must be auto, cpu, cuda or cuda:N"),
    ({"policy.device": "cuda:x"}, "policy.device = 'cuda:x': must be auto, cpu, cuda or cuda:N"),
    ({"dynamics.fc": 32}, "dynamics.fc = 32: must be a list of one or more integers >= 1, e.g. [32]"),
    ({"dynamics.fc": [32, 0]}, "dynamics.fc = [32, 0]: must be a list of one or more integers >= 1"),
    ({"policy.hidden": []}, "policy.hidden = []: must be a list of one or more integers >= 1"),
    ({"policy.h_max": 0}, "policy.h_max = 0: must be an integer >= 1"),
    ({"decode.workers": "two"}, "decode.workers = 'two': must be an integer >= 1"),
    ({"decode.workers": 0}, "decode.workers = 0: must be an integer >= 1"),
    ({"decode.pre_roll_s": -1}, "decode.pre_roll_s = -1: must be a number >= 0"),  # was an IndexError in a worker
    ({"collect.pre_roll_s": -1},
     "collect.pre_roll_s = -1: must be a list [low, high] of numbers >= 0 with low <= high"),
    ({"collect.pre_roll_s": [-1, 0.5]},
     "collect.pre_roll_s = [-1, 0.5]: must be a list [low, high] of numbers >= 0 with low <= high"),
    ({"collect.pre_roll_s": [1.2, 0.8]},
     "collect.pre_roll_s = [1.2, 0.8]: must be a list [low, high] of numbers >= 0 with low <= high"),
    ({"dynamics.h": 1}, "dynamics.h = 1: must be an integer >= 2"),
    ({"dynamics.dropout": 1.0}, "dynamics.dropout = 1.0: must be a number in [0, 1)"),
    ({"dynamics.lr": 0}, "dynamics.lr = 0: must be a number > 0"),
    ({"dynamics.lr": float("nan")}, "dynamics.lr = nan: must be a number > 0"),
    ({"dynamics.graph": "newton"}, "dynamics.graph = 'newton': must be one of gru, physics"),
    ({"dynamics.baselines": "yes please"}, "dynamics.baselines = 'yes please': must be true or false"),
    ({"evaluate.repetitions": True}, "evaluate.repetitions = true: must be an integer >= 1"),
    ({"evaluate.track": "moon"}, "evaluate.track = 'moon': must be one of test_track, hil_rig"),
    ({"decode.limits.max_gap_periods": 0}, "decode.limits.max_gap_periods = 0: must be an integer >= 1"),
    ({"decode.limits.max_checksum_error_rate": 2}, "decode.limits.max_checksum_error_rate = 2: must be a number in "
                                                   "[0, 1]"),
    ({"decode.val_share": None}, "decode.val_share = null: must be a number in [0, 1)"),
    ({"decode.dbc": 3}, "decode.dbc = 3: must be a string or null"),
    ({"decode.segment": "drive"}, "decode.segment = 'drive': must be one of applications, whole"),
    ({"decode.extra_campaigns": ["../x"]},
     "decode.extra_campaigns = ['../x']: must be a list of strings, each a folder name under data/raw"),
    ({"collect.campaign": "a/b"}, "collect.campaign = 'a/b': must be a folder name under data/raw (no path)"),
    ({"collect.controllers": ["rule", "pid"]}, "collect.controllers = ['rule', 'pid']: must be a list of one or "
                                               "more strings, each one of no_control, rule, random, random_hold, "
                                               "random_hold_all, abs"),
    ({"collect.log_format": "mp4"}, "collect.log_format = 'mp4': must be one of blf, asc, log, trc, csv"),
    ({"collect.start_time": "2026-06-01T09:00:00"}, "collect.start_time = '2026-06-01T09:00:00': must be an ISO "
                                                    "8601 time with a UTC offset, e.g. '2026-06-01T09:00:00+00:00'"),
    ({"collect.val_runs_per_cell": 6}, "collect.val_runs_per_cell = 6: must be fewer than runs_per_cell (6)"),
    ({"policy.seeds": []}, "policy.seeds = []: must be a list of one or more integers >= 0"),
    ({"policy.slip_band": [0.3, 0.05]},
     "policy.slip_band = [0.3, 0.05]: must be a list [low, high] of numbers in [0, 1] with low < high"),
    ({"policy.gamma": 1.0}, "policy.gamma = 1.0: must be a number in [0, 1)"),
    ({"policy.decisions": "pedal"}, "policy.decisions = 'pedal': must be one of valve, slip, slip_yaw"),
    ({"policy.warmup_iterations": 5}, "policy.warmup_iterations = 5: must be >= n_step x decision_steps (10): the "
                                      "first update needs a complete transition"),
    ({"decode.brake_off_n": 50.0}, "decode.brake_off_n = 50: must be at most brake_on_n (30): a press is released "
                                   "below it"),
    ({"dynamics.worlds": "lane"}, "dynamics.worlds = 'lane': must be one of run, surface"),
    ({"dynamics.graph": "physics", "dynamics.latent": 2},
     "dynamics.latent = 2: must be 0 with graph: physics (the physics graph draws recorded worlds)"),
    ({"policy": 3}, "policy = 3: must be a mapping of its keys"),
]


@pytest.mark.parametrize("edit,line", VALUES, ids=[next(iter(e)) + "=" + repr(next(iter(e.values()))) for e, _ in
                                                   VALUES])
def test_a_bad_value_is_one_line_with_the_file_the_key_path_and_the_allowed_range(tmp_path, edit, line):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(_with(edit), sort_keys=False))
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value) == f"{path}: {line}"


@pytest.mark.parametrize("edit,line", [
    ({"dynamics.epoch": 3}, "dynamics.epoch: unknown key (did you mean epochs?); dynamics keys: baselines, batch, "),
    ({"policy.seed": 3}, "policy.seed: unknown key (did you mean seeds?); policy keys: aug_high_kmh, "),
    ({"decode.limits.max_gap": 3}, "decode.limits.max_gap: unknown key (did you mean max_gap_periods?); "
                                   "decode.limits keys: max_backwards_s, "),
    ({"collect.name": "x"}, "collect.name: unknown key; collect keys: campaign, controllers, "),
    ({"dynamic.epochs": 3}, "dynamic: unknown key (did you mean dynamics?); top-level keys: collect, decode, "
                            "dynamics, evaluate, policy"),
])
def test_an_unknown_key_names_the_closest_and_the_real_keys(tmp_path, edit, line):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(_with(edit), sort_keys=False))
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value).startswith(f"{path}: {line}") and "\n" not in str(err.value)


def test_an_unquoted_yaml_timestamp_is_taken_as_its_text(tmp_path):
    path = tmp_path / "params.yaml"
    text = (ROOT / "params.yaml").read_text()
    assert 'start_time: "2026-06-01T09:00:00+00:00"' in text
    path.write_text(text.replace('start_time: "2026-06-01T09:00:00+00:00"', "start_time: 2026-06-01T09:00:00+00:00"))
    assert collect_config(load_params(path)).start_time == "2026-06-01T09:00:00+00:00"


def test_every_problem_of_the_file_is_listed_at_once_one_line_each(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(_with({"dynamics.batch": 0, "dynamics.fc": 32, "policy.h_max": 0,
                                          "decode.workers": "2"}), sort_keys=False))
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value).splitlines() == [
        f"{path}: decode.workers = '2': must be an integer >= 1",
        f"{path}: dynamics.batch = 0: must be an integer >= 1",
        f"{path}: dynamics.fc = 32: must be a list of one or more integers >= 1, e.g. [32]",
        f"{path}: policy.h_max = 0: must be an integer >= 1"]


@pytest.mark.parametrize("text,where,problem", [
    ("dynamics:\n  epochs: 3\n  batch: [1\n", ":4:1",
     "expected ',' or ']', but got '<stream end>' (while parsing a flow sequence at line 3, column 10)"),
    ("dynamics:\n\tepochs: 3\n", ":2:1", "found character '\\t' that cannot start any token"),
    ("dynamics:\n  epochs: 3\n lr: 2\n", ":3:2",
     "expected <block end>, but found '<block mapping start>' (while parsing a block mapping at line 1, column 1)"),
    ("dynamics:\n  epochs: 3\n  epochs: 4\n", ":3:3", "key 'epochs' given twice (first on line 2)"),
    ('collect:\n  campaign: "tiny\n', ":3:1",
     "found unexpected end of stream (while scanning a quoted scalar at line 2, column 13)"),
    ("dynamics:\n  epochs: 3\x01\n", ":2", "character U+0001 is not allowed"),
])
def test_a_yaml_syntax_error_is_one_line_with_the_file_line_and_column(tmp_path, text, where, problem):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value) == f"{path}{where}: not valid YAML: {problem}"


@pytest.mark.parametrize("content,line", [
    (b"", "expected a mapping of stage sections (collect, decode, dynamics, policy, evaluate); it is empty"),
    (b"- collect\n", "expected a mapping of stage sections (collect, decode, dynamics, policy, evaluate); got "
                     "['collect']"),
    (b"dynamics:\n  epochs: 3 # \xe9poques\n", ":2: not UTF-8 text (byte 24); a parameter file is UTF-8 YAML"),
])
def test_a_file_that_is_not_a_parameter_mapping_is_one_line(tmp_path, content, line):
    path = tmp_path / "params.yaml"
    path.write_bytes(content)
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value) == f"{path}{'' if line.startswith(':') else ': '}{line}"


STAGES = {  # the stage commands (and the others that read params.yaml); each reads the whole file first
    "collect": ["collect", "--out", "{out}", "--metrics", "{out}/m.json"],
    "decode": ["decode", "{out}/logs", "--out", "{out}/dec", "--metrics", "{out}/m.json", "--no-track"],
    "train-dynamics": ["train-dynamics", "--decoded", "{out}/dec", "--out", "{out}/dyn", "--metrics", "{out}/m.json"],
    "train-policy": ["train-policy", "--decoded", "{out}/dec", "--dynamics", "{out}/dyn", "--out", "{out}/pol",
                     "--metrics", "{out}/m.json"],
    "evaluate": ["evaluate", "--policy", "{out}/pol", "--dynamics", "{out}/dyn", "--out", "{out}/eval",
                 "--metrics", "{out}/m.json"],
}


@pytest.mark.parametrize("command", STAGES)
@pytest.mark.parametrize("edit,line", [VALUES[0], VALUES[2], VALUES[4], VALUES[6], VALUES[9], VALUES[10],
                                       VALUES[12]], ids=["epochs", "batch", "device", "fc", "h_max", "workers",
                                                         "pre_roll_s"])
def test_every_stage_refuses_a_bad_file_before_any_work(tmp_path, capsys, command, edit, line):
    """Whichever section is wrong, each stage stops at once with the one line and exit code 2: nothing is written
    and the earlier outputs are as they were."""
    path, out = tmp_path / "params.yaml", tmp_path / "out"
    path.write_text(yaml.safe_dump(_with(edit), sort_keys=False))
    for folder in ("logs", "dec", "dyn", "pol", "eval"):  # earlier outputs
        (out / folder).mkdir(parents=True)
        (out / folder / "kept.txt").write_text(folder)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    args = [a.format(out=out) for a in STAGES[command]]
    assert main([*args, "--params", str(path)]) == 2
    assert capsys.readouterr().err == f"reinvbc {command}: error: {path}: {line}\n"
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert all((out / f / "kept.txt").read_text() == f for f in ("logs", "dec", "dyn", "pol", "eval"))


def test_the_real_params_and_every_profile_validate():
    """The schema and the files cannot drift apart: params.yaml and each profile over it are accepted, and each
    profile only changes keys params.yaml has."""
    profiles = sorted((ROOT / "profiles").glob("*.yaml"))
    assert len(profiles) >= 2
    assert check_all(ROOT / "params.yaml", ROOT) == [str(ROOT / "params.yaml"), *map(str, profiles)]
    for prof in profiles:
        for section, keys in yaml.safe_load(prof.read_text()).items():
            assert set(keys) <= set(BASE[section]), (prof.name, set(keys) - set(BASE[section]))
    check_params(BASE, "params.yaml")


@pytest.fixture
def project(tmp_path, monkeypatch):
    """A copy of params.yaml and the profiles, as the working directory."""
    shutil.copy(ROOT / "params.yaml", tmp_path / "params.yaml")
    shutil.copytree(ROOT / "profiles", tmp_path / "profiles")
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("text,line", [
    ("dynamics:\n  fc: 32\n", "dynamics.fc = 32: must be a list of one or more integers >= 1, e.g. [32]"),
    ("policy:\n  h_max: 0\n  envz: 8\n", "policy.envz: unknown key (did you mean envs?); policy keys: "),
    ("policy:\n  envs: 8\n envs: 9\n", None),
    ("- dynamics\n", "a profile is a mapping of stage sections, got ['dynamics']"),
])
def test_a_bad_profile_is_named_by_its_file(project, capsys, text, line):
    bad = project / "profiles" / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(ValueError) as err:
        apply_profile(load_params("params.yaml"), "bad")
    first = str(err.value).splitlines()[0]
    if line is None:  # a syntax error: the file, line and column
        assert first.startswith("profiles/bad.yaml:3:2: not valid YAML: expected <block end>")
    else:
        assert first.startswith(f"profiles/bad.yaml: {line}")
    assert main(["params", "--profile", "bad", "--write", "out.yaml"]) == 2
    assert capsys.readouterr().err.startswith(f"reinvbc params: error: {first}")
    assert not (project / "out.yaml").exists()  # a bad merged file is never written
    assert main(["params", "--check"]) == 2
    err_text = capsys.readouterr().err
    assert err_text.startswith(f"reinvbc params: error: {first}") and "paper.yaml" not in err_text
    bad.unlink()
    assert main(["params", "--check"]) == 0
    assert capsys.readouterr().out.splitlines() == ["params.yaml: valid", "profiles/paper.yaml: valid",
                                                    "profiles/tiny.yaml: valid"]


def test_an_unknown_profile_names_the_known_ones(project):
    with pytest.raises(FileNotFoundError, match=r"unknown profile 'tyni'; known: default, paper, tiny"):
        apply_profile(load_params("params.yaml"), "tyni")


def test_yaml_1_2_floats_and_merge_keys_read_as_dvc_reads_them(tmp_path):
    """``lr: 1e-4`` (the paper's value, as its comment writes it) is a number, as DVC's YAML 1.2 parser reads it,
    not PyYAML's string; a ``<<:`` merge is YAML, and the mapping's own keys override what it brings."""
    base = yaml.safe_load((ROOT / "params.yaml").read_text())
    merged = tmp_path / "params.yaml"
    merged.write_text((ROOT / "params.yaml").read_text().replace("  lr: 0.001 ", "  lr: 1e-4 ", 1).replace(
        "  limits:", "  limits:\n    <<: {max_gap_periods: 5, max_backwards_s: 0.002}", 1))
    got = load_params(merged)
    assert got["dynamics"]["lr"] == pytest.approx(1e-4) and isinstance(got["dynamics"]["lr"], float)
    assert got["decode"]["limits"] == base["decode"]["limits"]  # every merged key overridden by the file's own
