"""Independent tasks on a Ray cluster: many logs to decode (``reinvbc decode --ray ADDRESS``), many seeds to train.

:func:`fan_out` connects to a running cluster (``ray start --head`` on one node, ``ray start --address`` on the
others; ``auto`` finds the one this machine belongs to), runs the items as tasks, shows progress as they finish,
and returns the results in the order of the items, whatever order they finished in. Items go in batches, about
four tasks per CPU, so that a short item does not pay a task's overhead alone. An item that raises, or whose
worker process dies (its batch with it), is a :class:`Failed` in its place; the others are kept. Tasks are not
retried: a log that crashes a decoder crashes it again.

The tasks' code is the installed ``pipeline`` package and their files are paths: every node needs the project
installed and the inputs and the output folder at the same paths (one machine, or a shared folder); a task
runs in the caller's working folder, so relative paths mean the same there. Ray's usage
statistics are off (``RAY_USAGE_STATS_ENABLED=0``), as the project is offline.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

ENV = "REINVBC_RAY_ADDRESS"  #: the cluster the decode stage fans out on when set (``dvc repro`` included)
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")


@dataclass(frozen=True)
class Failed:
    """A task that raised or whose worker died: its item, and the error in one line."""

    item: Any
    error: str


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ImportError("Ray is not installed: pip install -e '.[team]' (or run without --ray)") from None
    return ray


def connect(address: str) -> bool:
    """Connect this process to the Ray cluster at ``address`` (``host:port`` or ``auto``) unless it is already;
    returns whether this call connected (so the caller disconnects). ConnectionError in one line when none
    answers there."""
    ray = _import_ray()
    if ray.is_initialized():
        return False
    try:
        ray.init(address=address, log_to_driver=False, logging_level="ERROR")
    except (ConnectionError, RuntimeError) as exc:
        raise ConnectionError(f"no Ray cluster at {address!r} ({str(exc).splitlines()[0]}); start one with "
                              "`ray start --head`") from None
    return True


def _apply(fn: Callable[..., Any], batch: list[tuple], cwd: str, env: dict[str, str]) -> list[tuple[bool, Any]]:
    """What one task runs: ``fn(*args)`` for each ``args`` of ``batch``, in folder ``cwd`` (the caller's, so that
    relative paths mean the same) with the variables ``env`` set (a worker process has the environment of the node
    that started it); ``(True, result)`` or ``(False, error)`` for each."""
    os.chdir(cwd)
    os.environ.update(env)
    out = []
    for args in batch:
        try:
            out.append((True, fn(*args)))
        except Exception as exc:  # noqa: BLE001  (one item's failure is its own, not its batch's)
            out.append((False, _one_line(exc)))
    return out


def _one_line(exc: BaseException) -> str:
    """A task's error as one line: the original exception's type and message where Ray wrapped it."""
    cause = getattr(exc, "cause", None) or exc
    text = " ".join(str(cause).split()) or "no message"
    return f"{type(cause).__name__}: {text}"[:500]


def fan_out(fn: Callable[..., Any], items: Sequence[tuple], address: str, desc: str = "tasks",
            progress: bool = True, num_cpus: float = 1, env: dict[str, str] | None = None,
            batch: int | None = None) -> list[Any]:
    """``fn(*item)`` for every item of ``items`` on the cluster at ``address``, ``batch`` items a task (default:
    about four tasks per CPU of the cluster, so that a short item does not pay a task's overhead alone) and
    ``num_cpus`` CPUs a task; the results in the items' order, a :class:`Failed` for each item that raised or whose
    worker died (the whole batch then). ``fn`` must be importable on the workers (a module's function, or a
    ``functools.partial`` of one); ``env``: variables a task needs from the caller's environment."""
    ray = _import_ray()
    own = connect(address)
    try:
        if batch is None:
            cpus = max(1.0, float(ray.cluster_resources().get("CPU", 1.0)) / num_cpus)
            batch = max(1, math.ceil(len(items) / (4 * cpus)))
        task = ray.remote(max_retries=0, num_cpus=num_cpus)(_apply)
        cwd = os.getcwd()
        starts = list(range(0, len(items), batch))
        refs = [task.remote(fn, [tuple(x) for x in items[i:i + batch]], cwd, dict(env or {})) for i in starts]
        where = dict(zip(refs, starts, strict=True))
        out: list[Any] = [None] * len(items)
        pending = list(refs)
        with tqdm(total=len(items), desc=desc, unit="item", disable=not progress) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    first = where[ref]
                    n = min(batch, len(items) - first)
                    try:
                        results = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # its worker died (or Ray could not run it)
                        results = [(False, _one_line(exc))] * n
                    for k, (ok, value) in enumerate(results):
                        out[first + k] = value if ok else Failed(items[first + k], value)
                    bar.update(n)
        return out
    finally:
        if own:
            ray.shutdown()
