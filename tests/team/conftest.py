"""A real team set-up, started and stopped by the tests: PostgreSQL (initdb / pg_ctl in a temporary folder) and
``mlflow server --serve-artifacts`` over it, both on 127.0.0.1 (``pipeline/server.py``), the tiny pipeline run
once against it with ``dvc repro`` (``MLFLOW_TRACKING_URI`` set), and a Ray cluster of two nodes; shared by the
tests of this folder."""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
from pathlib import Path

import pytest

from tests.conftest import run_ok, tiny_project


def free_port() -> int:
    """A TCP port nothing listens on now, on 127.0.0.1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def need_postgres() -> None:
    """Skip unless PostgreSQL's server programs and its driver (the team extra) are here."""
    pytest.importorskip("psycopg2", reason="the team extra is not installed (pip install -e '.[team]')")
    from pipeline import server

    try:
        server.pg_bin("initdb")
    except FileNotFoundError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def tracking_server():
    """The address of a fresh tracking server on PostgreSQL, and the folder holding its database and artefacts.
    The folder is made under /tmp with mode 755, so that user ``postgres`` can reach it when the tests run as
    root (pytest's own temporary folders are private to the user)."""
    need_postgres()
    from pipeline import server, ui

    folder = Path(tempfile.mkdtemp(prefix="reinvbc-team-"))
    folder.chmod(0o755)
    pg = server.Postgres(folder / "postgres", free_port())
    proc = None
    try:
        pg.start()
        port = free_port()
        proc = server.start_mlflow(pg.uri(), folder, port, workers=1)
        yield ui.base_url("127.0.0.1", port), folder
    finally:
        if proc is not None:
            ui.stop(proc)
        pg.stop()
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="session")
def team_project(tracking_server, tmp_path_factory):
    """A tiny-profile copy of the project after ``dvc repro`` logged every stage to the server: its folder, the
    environment its commands run in (``MLFLOW_TRACKING_URI`` set), the server's address and folder."""
    uri, folder = tracking_server
    dst = tmp_path_factory.mktemp("team") / "proj"
    env = {**tiny_project(dst), "MLFLOW_TRACKING_URI": uri}
    run_ok(["dvc", "repro"], dst, env, timeout=1200)
    return dst, env, uri, folder


@pytest.fixture(scope="session")
def ray_cluster(tmp_path_factory):
    """A real Ray cluster, a head and a worker node of one CPU each started by ``ray start``, in a network
    namespace whose only interface is loopback (``pipeline/localray.py``). Yields ``(address, prefix, env)``:
    commands that use it run as ``[*prefix, ...]`` with ``env``."""
    pytest.importorskip("ray", reason="the team extra is not installed (pip install -e '.[team]')")
    if os.geteuid() != 0 or not shutil.which("ip"):
        pytest.skip("the Ray cluster's network namespace needs root and iproute2 (ip netns)")
    from pipeline.localray import LocalCluster

    with LocalCluster(tmp_path_factory.mktemp("ray"), nodes=2, cpus=1) as cluster:
        yield cluster.address, cluster.prefix, cluster.env
