"""Profiles hold for one run: ``reinvbc params --use`` puts one in force and takes it back with the user's own
``params.yaml`` byte for byte (comments included), refuses to lose an edit, and ``make repro`` never leaves one in
force for the next run (real ``make`` and real ``dvc`` in a temporary git copy of the repository)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.config import load_params
from pipeline.profiles import active_profile, apply_profile
from tests.conftest import ROOT, copy_project

#: a user's own params.yaml: the real one with a comment of theirs, a blank line and no final newline
OWN = (ROOT / "params.yaml").read_bytes().replace(b"collect:\n", b"collect:   # mine, keep it\n\n", 1).rstrip(b"\n")


@pytest.fixture
def project(tmp_path, monkeypatch):
    """A working directory with the user's params.yaml and a copy of the profiles."""
    (tmp_path / "params.yaml").write_bytes(OWN)
    shutil.copytree(ROOT / "profiles", tmp_path / "profiles")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_a_profile_round_trip_gives_back_the_users_file_byte_for_byte(project, capsys):
    own = load_params("params.yaml")
    assert main(["params", "--use", "tiny"]) == 0
    assert "profile 'tiny' in force" in capsys.readouterr().out
    assert load_params("params.yaml") == apply_profile(own, "tiny")  # what DVC and the stages read
    assert (project / ".reinvbc" / "params.yaml").read_bytes() == OWN
    assert active_profile("params.yaml") == "tiny"
    assert main(["params", "--status"]) == 0 and "'tiny' in force" in capsys.readouterr().out
    # a second profile replaces the first, over the user's own file: never tiny + paper
    assert main(["params", "--use", "paper"]) == 0
    assert load_params("params.yaml") == apply_profile(own, "paper")
    assert load_params("params.yaml")["collect"]["runs_per_cell"] == own["collect"]["runs_per_cell"]  # tiny's 2 gone
    assert main(["params", "--profile", "tiny"]) == 0  # printing merges over the user's own file too
    printed = capsys.readouterr().out
    assert "# Profile" not in printed and "campaign: tiny" in printed
    assert main(["params", "--use", "default"]) == 0
    assert "'paper' taken back" in capsys.readouterr().out
    assert (project / "params.yaml").read_bytes() == OWN
    assert not (project / ".reinvbc" / "params.yaml").exists() and active_profile("params.yaml") == "default"
    assert main(["params", "--use", "default"]) == 0  # nothing in force: nothing to do, said so
    assert capsys.readouterr().out == "profile default: params.yaml is your own\n"
    assert (project / "params.yaml").read_bytes() == OWN


def test_writing_the_params_file_itself_puts_the_profile_in_force(project):
    """``--write params.yaml`` (the old way, still in scripts) no longer loses the user's file."""
    assert main(["params", "--profile", "tiny", "--write", "params.yaml"]) == 0
    assert active_profile("params.yaml") == "tiny" and (project / ".reinvbc" / "params.yaml").read_bytes() == OWN
    assert main(["params", "--use", "default"]) == 0 and (project / "params.yaml").read_bytes() == OWN


def test_an_edit_made_while_a_profile_is_in_force_is_never_lost(project, capsys):
    assert main(["params", "--use", "tiny"]) == 0
    edited = (project / "params.yaml").read_bytes() + b"# an edit\n"
    (project / "params.yaml").write_bytes(edited)
    for argv in (["params", "--use", "default"], ["params", "--use", "paper"]):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "params.yaml was edited while profile 'tiny' was in force: not restored, nothing changed" in err
        assert "--force" in err and err.count("\n") == 1
        assert (project / "params.yaml").read_bytes() == edited  # nothing changed
        assert (project / ".reinvbc" / "params.yaml").read_bytes() == OWN
    assert main(["params", "--use", "default", "--force"]) == 0
    assert (project / "params.yaml").read_bytes() == OWN
    assert (project / ".reinvbc" / "params.edited.yaml").read_bytes() == edited  # kept, not dropped


def test_a_file_written_for_a_profile_without_a_saved_original_is_refused(project, capsys):
    assert main(["params", "--profile", "tiny", "--write", "other.yaml"]) == 0
    shutil.copy(project / "other.yaml", project / "params.yaml")  # a tiny file as params.yaml, no original saved
    assert active_profile("params.yaml") == "tiny"
    for profile in ("default", "paper"):
        capsys.readouterr()
        assert main(["params", "--use", profile]) == 2
        assert "was written for profile 'tiny' (its first line says so)" in capsys.readouterr().err
        assert (project / "params.yaml").read_bytes() == (project / "other.yaml").read_bytes()


def test_a_bad_profile_changes_nothing(project, capsys):
    (project / "profiles" / "bad.yaml").write_text("policy:\n  envs: 0\n")
    for name in ("bad", "tyni"):
        assert main(["params", "--use", name]) == 2
        assert capsys.readouterr().err.startswith("reinvbc params: error: ")
        assert (project / "params.yaml").read_bytes() == OWN and not (project / ".reinvbc" / "profile.json").exists()


def _git_copy(dst: Path) -> dict[str, str]:
    """A git repository holding a committed copy of this project's files; the environment to run in it."""
    copy_project(dst)
    (dst / "params.yaml").write_bytes(OWN)
    (dst / "data" / "raw").mkdir(parents=True, exist_ok=True)  # decode's source dependency, for `dvc repro --dry`
    env = {**os.environ, "PYTHONPATH": str(dst), "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    env.pop("REINVBC_HOME", None)
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "base"]):
        subprocess.run(cmd, cwd=dst, env=env, check=True, capture_output=True)
    return env


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("make") is None, reason="no make on this machine")
def test_make_repro_runs_a_profile_for_one_run_only(tmp_path):
    """``make repro PROFILE=tiny`` runs tiny, and the plain ``make repro`` after it the default profile, with
    ``params.yaml`` (comments and all) unchanged in git; a profile a killed run left in force is taken back by the
    next plain ``make repro``. ``REPRO_ARGS="--dry decode"``: dvc prints decode's command (which names the
    campaign, tiny or abs54) instead of running the pipeline."""
    dst = tmp_path / "proj"
    env = _git_copy(dst)
    # this interpreter's environment as the Makefile's BIN; -o: never (re)install it
    make = ["make", "-s", "-o", ".venv/.installed", f"BIN={Path(sys.executable).parent}", "repro",
            "REPRO_ARGS=--dry decode"]

    def run(*extra: str) -> str:
        res = subprocess.run([*make, *extra], cwd=dst, env=env, capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stdout + res.stderr
        return res.stdout + res.stderr

    def clean() -> bool:
        return subprocess.run(["git", "status", "--porcelain"], cwd=dst, capture_output=True, text=True,
                              check=True).stdout == ""

    out = run("PROFILE=tiny")
    assert "profile 'tiny' in force" in out and "reinvbc decode data/raw/tiny " in out
    assert "profile 'tiny' taken back" in out
    assert (dst / "params.yaml").read_bytes() == OWN and clean()
    out = run()
    assert "profile default: params.yaml is your own" in out
    assert "reinvbc decode data/raw/abs54 " in out and "data/raw/tiny" not in out
    assert (dst / "params.yaml").read_bytes() == OWN and clean()
    # a run killed with tiny in force (the state `reinvbc params --use tiny` leaves): the next one is the default
    subprocess.run([sys.executable, "-m", "pipeline.cli", "params", "--use", "tiny"], cwd=dst, env=env, check=True,
                   capture_output=True)
    assert not clean()
    out = run("PROFILE=default")
    assert "profile 'tiny' taken back" in out and "reinvbc decode data/raw/abs54 " in out
    assert (dst / "params.yaml").read_bytes() == OWN and clean()
