"""Install time before and after the lock file, side by side in one run, each in a fresh venv in a temporary
folder:

1. before: ``pip install -e '.[dev,team]'`` (pip resolves pyproject.toml's ranges, as ``make install`` did);
2. after: ``pip install -r requirements.lock`` then ``pip install --no-deps -e '.[dev,team]'`` (``make install``).

Both read the same pip cache (whatever this machine has; a first install on a new machine downloads the same
wheels in both cases, so the difference is pip's resolution and what it fetches to resolve). Prints a table and
whether the two venvs hold the same packages.
Usage: ``python bench/install_time.py``.
"""

from __future__ import annotations

import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = "python3"


def venv(folder: Path) -> Path:
    subprocess.run([PYTHON, "-m", "venv", str(folder)], check=True)
    return folder / "bin" / "pip"


def timed(cmds: list[list[str]]) -> float:
    t0 = time.perf_counter()
    for cmd in cmds:
        res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if res.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{res.stderr[-3000:]}")
    return time.perf_counter() - t0


def frozen(pip: Path) -> list[str]:
    out = subprocess.run([str(pip), "freeze", "--exclude-editable"], capture_output=True, text=True, check=True)
    return sorted(line.replace("+cpu", "") for line in out.stdout.splitlines())


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        before, after = venv(Path(tmp) / "before"), venv(Path(tmp) / "after")
        t_before = timed([[str(before), "install", "-q", "-e", ".[dev,team]"]])
        t_after = timed([[str(after), "install", "-q", "-r", "requirements.lock"],
                         [str(after), "install", "-q", "--no-deps", "-e", ".[dev,team]"]])
        same = frozen(before) == frozen(after)
        n = len(frozen(after))
    print(f"## Install time, {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d')}\n| install | wall s |\n|---|---|")
    print(f"| pip resolves pyproject.toml (before) | {t_before:.0f} |\n| from requirements.lock (make install) | "
          f"{t_after:.0f} |")
    print(f"\nratio before/after: {t_before / t_after:.2f}; the same {n} packages in both venvs: {same}")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
