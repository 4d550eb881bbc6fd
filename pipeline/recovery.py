"""Interrupted stages: the temp outputs a killed writer left behind are cleaned at the next start of the stage.

:mod:`pipeline.fileio` writes every output beside its final path first: a folder as ``.NAME.XXXXXXXX.partial``
(the folder it replaces moves to ``.NAME.XXXXXXXX.old`` for the swap), a file as ``.partial-XXXXXXXX-NAME``.
A process killed mid-write (SIGKILL, power loss) leaves them there; the outputs themselves are never half
written.

Ownership is a lock, not a guess: while a stage runs it holds a shared ``flock`` on the parent folder of each of
its outputs (:func:`claim`), which the kernel drops when the process ends, however it ends. At the start, a
stage that gets the folder's lock *exclusively* knows that no live stage writes there, and removes the stale
temps of its own outputs' names — nothing else. When another live stage holds the folder the temps stay for a
later start. A folder swap cut between its two renames (``NAME`` gone, ``.NAME.*.old`` there) gets its previous
contents back instead of losing them.
"""

from __future__ import annotations

import functools
import inspect
import os
import re
import shutil
import sys
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, TypeVar

try:
    import fcntl
except ImportError:  # not POSIX: no locks, so nothing is ever removed
    fcntl = None

F = TypeVar("F", bound=Callable[..., Any])


def stale_pattern(name: str) -> re.Pattern[str]:
    """The names :mod:`pipeline.fileio` gives the temps of an output called ``name`` (group ``kind``: ``partial``
    or ``old`` for a folder's, empty for a file's)."""
    n = re.escape(name)
    return re.compile(rf"^(?:\.{n}\.[0-9a-f]{{8}}\.(?P<kind>partial|old)|\.partial-[0-9a-f]{{8}}-{n})$")


def clean(path: str | Path) -> list[str]:
    """Remove the temps of output ``path`` left by an interrupted writer; returns one line per thing done.

    Only call it while holding the parent folder's lock exclusively (:func:`claim` does)."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    pattern = stale_pattern(path.name)
    found = sorted(p for p in path.parent.iterdir() if pattern.match(p.name))
    done = []
    olds = [p for p in found if pattern.match(p.name)["kind"] == "old"]
    cut = any(pattern.match(p.name)["kind"] == "partial" for p in found)  # a swap cut between its renames leaves
    # its new folder beside the old one; an ``.old`` alone is a removal cut half-way, never put back
    if olds and cut and not os.path.lexists(path):  # killed between the swap's renames: the previous output back
        back = max(olds, key=lambda p: p.stat().st_mtime)
        os.replace(back, path)
        found.remove(back)
        done.append(f"restored {path} from {back.name} (a folder swap cut by an interrupted run)")
    for p in found:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
        done.append(f"removed {p} (left by an interrupted run)")
    return done


@contextmanager
def claim(*paths: str | Path | None) -> Iterator[list[str]]:
    """Hold the outputs ``paths`` (``None`` skipped) while the body runs: clean their stale temps when no other
    live stage writes beside them, then keep a shared lock on each parent folder until the body ends.

    Yields the lines of what was cleaned (also printed to stderr)."""
    parents: dict[Path, list[Path]] = {}
    for p in paths:
        if p is not None:
            p = Path(p).absolute()
            parents.setdefault(p.parent, []).append(p)
    done: list[str] = []
    with ExitStack() as stack:
        for parent, outs in sorted(parents.items()):
            if fcntl is None:
                break
            try:
                parent.mkdir(parents=True, exist_ok=True)
            except (FileExistsError, NotADirectoryError):  # a file on the way: the writer refuses it (fileio)
                continue
            fd = os.open(parent, os.O_RDONLY)
            stack.callback(os.close, fd)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:  # a live stage writes in this folder: its temps may be in use
                pass
            except OSError:  # no locks on this file system (NFS, CIFS): never clean what may be in use
                continue
            else:
                for out in outs:
                    done += clean(out)
            fcntl.flock(fd, fcntl.LOCK_SH)  # blocks only while another start is cleaning
        for line in done:
            print(f"reinvbc: {line}", file=sys.stderr)
        yield done


def claims(*names: str) -> Callable[[F], F]:
    """Decorate a stage's ``run``: :func:`claim` the outputs given by its arguments ``names`` for the call."""
    def wrap(fn: F) -> F:
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def run(*args: Any, **kwargs: Any) -> Any:
            bound = sig.bind(*args, **kwargs)
            bound.apply_defaults()
            with claim(*(bound.arguments[n] for n in names)):
                return fn(*args, **kwargs)
        return run  # type: ignore[return-value]
    return wrap
