"""Runs whose process died: each run records the process that owns it, and a stage's start marks FAILED the
RUNNING runs of processes on this host that ended without closing them (killed, crashed). Linux ``/proc`` gives a
process's start time, so a recycled pid is not mistaken for the owner.
"""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path

FAILED_TAG = "reinvbc.failed_reason"  #: why :func:`fail_orphans` marked a run FAILED


def _start_ticks(pid: int) -> str | None:
    """When process ``pid`` started (clock ticks since boot, Linux ``/proc``), or None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat[stat.rindex(")") + 2:].split()[19]  # field 22, counted after "pid (comm)"


def owner_tags() -> dict[str, str]:
    """Tags naming this process, for a run it opens: pid, host and (Linux) the pid's start time."""
    tags = {"reinvbc.pid": str(os.getpid()), "reinvbc.host": socket.gethostname()}
    start = _start_ticks(os.getpid())
    return tags | ({"reinvbc.pid_start": start} if start else {})


def _alive(pid: int, start: str | None) -> bool:
    """Whether ``pid`` is still the process that was recorded (same start time, where both are known)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        pass
    now = _start_ticks(pid)
    return not (start and now and now != start)


def fail_orphans(exp_id: str) -> list[str]:
    """Mark FAILED the RUNNING runs of experiment ``exp_id`` whose owning process (:func:`owner_tags`) on this
    host no longer exists — killed or crashed without closing them; returns their ids. Runs of other hosts, of
    live processes, or without owner tags are left alone."""
    import mlflow  # after pipeline.tracking turned telemetry off

    client = mlflow.MlflowClient()
    host, me = socket.gethostname(), os.getpid()
    failed = []
    for run in client.search_runs([exp_id], "attributes.status = 'RUNNING'", max_results=1000):
        tags = run.data.tags
        pid = tags.get("reinvbc.pid", "")
        if tags.get("reinvbc.host") != host or not pid.isdigit() or _alive(int(pid), tags.get("reinvbc.pid_start")):
            continue
        why = (f"process {pid} on {host} ended without closing the run (killed or crashed); marked FAILED at the "
               f"start of a later stage (pid {me})")
        client.set_tag(run.info.run_id, FAILED_TAG, why)
        client.set_terminated(run.info.run_id, "FAILED")
        print(f"reinvbc: MLflow run {run.info.run_id} ({run.info.run_name}): {why}", file=sys.stderr)
        failed.append(run.info.run_id)
    return failed
