"""The MLflow UI over the project's store, opened on the training runs (``make ui``, ``python -m pipeline.ui``).

MLflow 3's UI opens an experiment on its GenAI pages ("Send your first trace") unless the address asks for the
model-training view: :func:`urls` gives the addresses with ``?workflowType=machine_learning``. The server is
``mlflow server`` over ``sqlite:///<root>/mlflow.db`` with one worker and no job runner (it answers in 25-35 s on
two cores; four workers and the job runner took about two minutes), bound to 127.0.0.1 unless told otherwise.
Ctrl-C (or SIGTERM) stops the server and every process it started. With ``MLFLOW_TRACKING_URI`` set to a team's
server (:mod:`pipeline.backend`) and no ``--root``, nothing is started: it prints that server's pages.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from pipeline import backend

ML_VIEW = "workflowType=machine_learning"  #: the query that opens MLflow 3's model-training pages
#: No job runner: its nine huey consumers serve GenAI jobs (scorers, trace roll-ups) the project has none of, and
#: slow the start and the stop.
SERVER_ENV = {"MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}


def base_url(host: str, port: int) -> str:
    """``http://host:port`` (an IPv6 host in brackets; a wildcard bind answered on 127.0.0.1)."""
    host = {"0.0.0.0": "127.0.0.1", "::": "::1"}.get(host, host)
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def urls(base: str, experiment_id: str) -> dict[str, str]:
    """The UI pages a user needs: the experiment's runs, its logged models, the model registry."""
    return {"runs": f"{base}/#/experiments/{experiment_id}/runs?{ML_VIEW}",
            "models": f"{base}/#/experiments/{experiment_id}/models?{ML_VIEW}",
            "registry": f"{base}/#/models"}  # outside an experiment the query changes nothing


def run_url(base: str, experiment_id: str, run_id: str) -> str:
    """One run's metric charts (grouped by the part of each metric name before ``/``), in the model-training view."""
    return f"{base}/#/experiments/{experiment_id}/runs/{run_id}/model-metrics?{ML_VIEW}"


def ready_text(experiment_id: str, pages: dict[str, str], where: str = "Ctrl-C stops it.") -> str:
    """What a user reads once the UI answers: the addresses, and where runs, models and the registry are.
    ``where``: what the first line says after the experiment (who runs the server)."""
    from pipeline.tracking import EXPERIMENT

    return (f"\nMLflow UI is up (experiment '{EXPERIMENT}', id {experiment_id}). {where}\n"
            f"  runs:           {pages['runs']}\n"
            f"  logged models:  {pages['models']}\n"
            f"  model registry: {pages['registry']}\n"
            "In the left bar: 'Runs' (one per pipeline stage; a run's 'Model metrics' tab holds its curves, grouped by "
            "the name before '/'), 'Models' (the models the runs logged), 'Model registry' (registered versions and "
            "their aliases; the first time, MLflow shows its GenAI bar there: click 'Model training' at the top left "
            "once, it is remembered).")


def server_command(root: Path, host: str, port: int, workers: int = 1) -> list[str]:
    """``mlflow server`` over the project's store; new experiments keep their artefacts in ``<root>/mlruns``; no
    line per request (errors still show)."""
    return [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", f"sqlite:///{root / 'mlflow.db'}",
            "--default-artifact-root", (root / "mlruns").as_uri(), "--host", host, "--port", str(port),
            "--workers", str(workers), "--uvicorn-opts", "--no-access-log"]


def port_free(host: str, port: int) -> bool:
    """Whether a server could listen on ``host:port`` now (so one answering there later is ours, not another one);
    closed connections in TIME_WAIT do not count, as they do not stop uvicorn (SO_REUSEADDR)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def wait_until_up(proc: subprocess.Popen, base: str, timeout_s: float) -> None:
    """Poll ``<base>/health`` every 0.5 s until it answers 200; raise when the server exits or ``timeout_s``
    (seconds) pass."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"mlflow server exited with status {proc.returncode} before answering")
        try:
            with urllib.request.urlopen(f"{base}/health", timeout=2) as resp:
                if resp.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.5)
    raise TimeoutError(f"mlflow server did not answer at {base} within {timeout_s:.0f} s")


def _group_alive(pgid: int) -> bool:
    """Whether any process of group ``pgid`` is left."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stop(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM the server's process group (mlflow, uvicorn, its job runner); SIGKILL what is left after
    ``grace_s`` seconds."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        proc.wait()
        return
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        if proc.poll() is not None and not _group_alive(proc.pid):
            return
        time.sleep(0.2)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)


def _interrupt(signum: int, frame: object) -> None:
    """SIGINT (Ctrl-C, also where a shell started us with it ignored) and SIGTERM: stop the server."""
    raise KeyboardInterrupt


@contextlib.contextmanager
def until_interrupted():
    """Inside the block SIGINT and SIGTERM raise KeyboardInterrupt (a server in the foreground stops on either);
    the previous handlers come back after it."""
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def add_options(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The UI's options on ``p`` (``python -m pipeline.ui`` and ``reinvbc ui`` share them)."""
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default: %(default)s, this machine only)")
    p.add_argument("--port", type=int, default=5000, help="TCP port (default: %(default)s)")
    p.add_argument("--root", type=Path, default=None,
                   help="project folder holding mlflow.db and mlruns/ (default: $REINVBC_HOME, else the working "
                        "folder)")
    p.add_argument("--workers", type=int, default=1, help="server processes (default: %(default)s; each adds start-up "
                                                          "time and memory)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds to wait for the server (default: %(default)s)")
    return p


DESCRIPTION = ("The MLflow UI over the project's store, opened on the training runs; prints the pages a user needs "
               "(runs, logged models, model registry), serves until Ctrl-C.")


def build_parser() -> argparse.ArgumentParser:
    """``python -m pipeline.ui`` options."""
    return add_options(argparse.ArgumentParser(prog="python -m pipeline.ui", description=DESCRIPTION))


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.ui``: :func:`serve` with the command line's options."""
    return serve(build_parser().parse_args(argv))


def team_ui(shared: str) -> int:
    """``MLFLOW_TRACKING_URI`` names the team's store: print the pages of its server (nothing is started here);
    a database, or a server that does not answer, is one line and exit status 2."""
    from pipeline import tracking

    if not backend.is_server(shared):
        print(f"reinvbc ui: error: {backend.ENV} names a database ({backend.redact(shared)}), not a server to open: "
              "start one over it (`reinvbc server`, or `mlflow server --backend-store-uri ...`) and set "
              f"{backend.ENV} to its address", file=sys.stderr)
        return 2
    try:
        with urllib.request.urlopen(f"{shared}/health", timeout=10) as r:
            r.read()
        exp_id = tracking.configure()
    except Exception as exc:  # noqa: BLE001  (any failure to reach it is the same answer to the user)
        print(f"reinvbc ui: error: the tracking server {shared} does not answer ({exc}); is it running?",
              file=sys.stderr)
        return 2
    print(ready_text(exp_id, urls(shared, exp_id), where=f"The team's server ({backend.ENV}); nothing was started "
                                                         "here."), flush=True)
    return 0


def serve(args: argparse.Namespace) -> int:
    """Start the UI, print where things are, serve until Ctrl-C; returns the exit status."""
    from pipeline import tracking

    if not args.root:
        try:
            shared = backend.shared_uri(root=tracking.project_root())
        except backend.TrackingUriError as exc:
            print(f"reinvbc ui: error: {exc}", file=sys.stderr)
            return 2
        if shared:
            return team_ui(shared)
    root = Path(args.root).resolve() if args.root else tracking.project_root()
    if not port_free(args.host, args.port):
        print(f"reinvbc ui: error: {args.host}:{args.port} is in use (another MLflow UI?); choose another with "
              "--port (make ui PORT=5001)", file=sys.stderr)
        return 2
    if not (root / "mlflow.db").is_file():
        print(f"reinvbc ui: no MLflow store at {root / 'mlflow.db'} yet (make repro fills it); starting over an "
              "empty one", file=sys.stderr)
    try:
        exp_id = tracking.configure(root)
    except ValueError as exc:
        print(f"reinvbc ui: error: {exc}", file=sys.stderr)
        return 2
    base = base_url(args.host, args.port)
    print(f"reinvbc ui: starting MLflow over {root / 'mlflow.db'} (about 30 s) ...", flush=True)
    proc = None
    with until_interrupted():
        try:
            proc = subprocess.Popen(server_command(root, args.host, args.port, args.workers), cwd=root,
                                    start_new_session=True,
                                    env={**os.environ, **tracking.OFFLINE_ENV, **SERVER_ENV})
            wait_until_up(proc, base, args.timeout)
            print(ready_text(exp_id, urls(base, exp_id)), flush=True)
            return proc.wait()
        except KeyboardInterrupt:
            return 0
        except (RuntimeError, TimeoutError) as exc:
            print(f"reinvbc ui: error: {exc}", file=sys.stderr)
            return 1
        finally:
            if proc is not None:
                stop(proc)
                print("reinvbc ui: MLflow stopped", file=sys.stderr)

if __name__ == "__main__":
    sys.exit(main())
