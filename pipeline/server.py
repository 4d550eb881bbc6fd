"""A team's tracking server on one machine, to try it out (``reinvbc server``, ``make server``): PostgreSQL as
MLflow's backend store (runs, metrics, the model registry) and ``mlflow server --serve-artifacts`` in front of it,
which stores every artefact in a folder it owns and serves them over HTTP (``mlflow-artifacts:/``), so a client
needs the server's address only.

Everything lives under one folder (``--dir``): ``postgres/`` (the database cluster), ``artifacts/`` and the logs.
A second start reuses both. PostgreSQL and MLflow listen on 127.0.0.1 only, with trust authentication: this is a
trial set-up, not a hardened one (a team's own server needs passwords, TLS, and a bucket or a shared folder behind
``--artifacts-destination``; README "Running as a team"). As root (CI, containers) PostgreSQL runs as user
``postgres``, which must be able to reach ``--dir``. Needs ``pip install -e '.[team]'`` (the PostgreSQL driver).
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline import ui

DB_USER = "reinvbc"  #: the cluster's superuser (trust authentication on 127.0.0.1)
DB_NAME = "mlflow"  #: MLflow's database
DESCRIPTION = ("Start a tracking server for a team, to try it out on this machine: PostgreSQL as MLflow's backend "
               "store and `mlflow server --serve-artifacts` in front of it, both on 127.0.0.1, data kept in --dir. "
               "Prints the MLFLOW_TRACKING_URI to export; Ctrl-C stops both.")


def pg_bin(name: str) -> str:
    """The path of PostgreSQL program ``name`` (``initdb``, ``pg_ctl``): on PATH, else Debian's
    ``/usr/lib/postgresql/<version>/bin``; FileNotFoundError naming what to install when absent."""
    found = shutil.which(name) or next(iter(sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"), reverse=True)),
                                       None)
    if not found:
        raise FileNotFoundError(f"{name}: not found; install PostgreSQL's server (Debian: apt-get install "
                                "postgresql)")
    return found


def _as_owner(cmd: list[str]) -> list[str]:
    """``cmd`` as user ``postgres`` when we are root (PostgreSQL refuses to run as root), else as it is."""
    return ["runuser", "-u", "postgres", "--", *cmd] if os.geteuid() == 0 else cmd


@dataclass(frozen=True)
class Postgres:
    """A PostgreSQL cluster in ``data`` listening on 127.0.0.1:``port``."""

    data: Path
    port: int

    def uri(self, db: str = DB_NAME) -> str:
        """SQLAlchemy's address of database ``db`` (the psycopg2 driver)."""
        return f"postgresql+psycopg2://{DB_USER}@127.0.0.1:{self.port}/{db}"

    def start(self, timeout_s: int = 60) -> None:
        """Create the cluster when ``data`` has none, start it and create MLflow's database when missing."""
        self.data.mkdir(parents=True, exist_ok=True)
        if os.geteuid() == 0:
            shutil.chown(self.data, "postgres", "postgres")
            self.data.chmod(0o700)
        if not (self.data / "PG_VERSION").is_file():
            _check(_as_owner([pg_bin("initdb"), "-D", str(self.data), "-U", DB_USER, "-A", "trust", "-E", "UTF8",
                              "--no-instructions"]), "initdb")
        opts = f"-p {self.port} -c listen_addresses=127.0.0.1 -c unix_socket_directories=''"
        _check(_as_owner([pg_bin("pg_ctl"), "-D", str(self.data), "-l", str(self.data / "server.log"), "-w", "-t",
                          str(timeout_s), "-o", opts, "start"]), f"pg_ctl start (see {self.data / 'server.log'})")
        self.create_database()

    def create_database(self, db: str = DB_NAME) -> None:
        """``CREATE DATABASE db`` unless it exists."""
        import psycopg2

        con = psycopg2.connect(host="127.0.0.1", port=self.port, user=DB_USER, dbname="postgres")
        con.autocommit = True
        try:
            with con.cursor() as cur:
                cur.execute("SELECT 1 FROM pg_database WHERE datname = %s", (db,))
                if cur.fetchone() is None:
                    cur.execute(f'CREATE DATABASE "{db}"')
        finally:
            con.close()

    def stop(self) -> None:
        """Stop the cluster (fast shutdown: open sessions are closed); nothing when it is not running."""
        if (self.data / "postmaster.pid").is_file():
            subprocess.run(_as_owner([pg_bin("pg_ctl"), "-D", str(self.data), "-m", "fast", "-w", "stop"]),
                           capture_output=True, text=True, timeout=120)


def _check(cmd: list[str], what: str) -> None:
    """Run ``cmd``; RuntimeError with its last output line when it fails."""
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if res.returncode != 0:
        last = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"{what} failed (status {res.returncode}): {last[0]}")


def server_command(backend_uri: str, artifacts: Path, host: str, port: int, workers: int = 1) -> list[str]:
    """``mlflow server`` over ``backend_uri`` that stores and serves the artefacts in folder ``artifacts``."""
    return [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", backend_uri, "--serve-artifacts",
            "--artifacts-destination", artifacts.resolve().as_uri(), "--host", host, "--port", str(port),
            "--workers", str(workers), "--uvicorn-opts", "--no-access-log"]


def start_mlflow(backend_uri: str, folder: Path, port: int, workers: int = 1,
                 timeout_s: float = 300.0) -> subprocess.Popen:
    """Start the tracking server on 127.0.0.1:``port`` (its log: ``folder/mlflow.log``) and wait until it
    answers; returns its process (stop it with :func:`pipeline.ui.stop`)."""
    from pipeline.tracking import OFFLINE_ENV

    (folder / "artifacts").mkdir(parents=True, exist_ok=True)
    if not ui.port_free("127.0.0.1", port):
        raise RuntimeError(f"127.0.0.1:{port} is in use; choose another with --port")
    with open(folder / "mlflow.log", "ab") as log:
        proc = subprocess.Popen(server_command(backend_uri, folder / "artifacts", "127.0.0.1", port, workers),
                                cwd=folder, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, **OFFLINE_ENV, **ui.SERVER_ENV})
    try:
        ui.wait_until_up(proc, ui.base_url("127.0.0.1", port), timeout_s)
    except (RuntimeError, TimeoutError) as exc:
        ui.stop(proc)
        raise RuntimeError(f"{exc} (see {folder / 'mlflow.log'})") from None
    return proc


def add_options(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``reinvbc server``'s options."""
    p.add_argument("--dir", type=Path, default=Path(".reinvbc/server"), help="where the database cluster, the "
                   "artefacts and the logs live (default: %(default)s; kept between starts)")
    p.add_argument("--port", type=int, default=5050, help="the tracking server's port (default: %(default)s)")
    p.add_argument("--pg-port", type=int, default=5433, help="PostgreSQL's port (default: %(default)s)")
    p.add_argument("--workers", type=int, default=2, help="server processes (default: %(default)s)")
    return p


def serve(args: argparse.Namespace) -> int:
    """Start PostgreSQL and the tracking server, print what to export, serve until Ctrl-C; returns the status."""
    folder = args.dir.resolve()
    pg = Postgres(folder / "postgres", args.pg_port)
    proc = None
    with ui.until_interrupted():
        try:
            print(f"reinvbc server: PostgreSQL in {pg.data} on 127.0.0.1:{pg.port} ...", flush=True)
            pg.start()
            print(f"reinvbc server: mlflow server on 127.0.0.1:{args.port}, artefacts in {folder / 'artifacts'} "
                  "(about 30 s) ...", flush=True)
            proc = start_mlflow(pg.uri(), folder, args.port, args.workers)
            print(f"\nThe team's tracking server is up. In every shell that should use it:\n"
                  f"  export MLFLOW_TRACKING_URI={ui.base_url('127.0.0.1', args.port)}\n"
                  "then `dvc repro`, `reinvbc pull`, `make ui` use it. Ctrl-C stops it; the data stay in "
                  f"{folder}.", flush=True)
            return proc.wait()
        except KeyboardInterrupt:
            return 0
        except (RuntimeError, FileNotFoundError, ImportError) as exc:
            print(f"reinvbc server: error: {exc}", file=sys.stderr)
            return 1
        finally:
            if proc is not None:
                ui.stop(proc)
            pg.stop()
            print("reinvbc server: stopped", file=sys.stderr)
