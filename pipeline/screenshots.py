"""Screenshots of the MLflow UI for the docs (``make screenshots``, after ``dvc repro``), and the browser they use.

:func:`serve` runs ``python -m pipeline.ui`` (the command ``make ui`` runs) and reads the addresses it prints;
:func:`browser` is headless Chromium driven by Playwright, the Debian ``/usr/bin/chromium`` (``make browser``),
with a fresh profile each time, so each picture is what a user sees on a first visit (the assistant panel and the
registry's "new UI" dialog closed, as a user closes them). tests/ui/ drives the same browser over the same
command. Writes ``docs/ui_runs.png`` (the runs page), ``docs/ui_policy_run.png`` (a train_policy seed run's SAC
curves, ``sac/`` typed in the chart search; every group is a section named by the part of the metric names before
``/``) and ``docs/ui_registry.png`` (the model registry, after the one click on "Model training" that MLflow
remembers). Needs the ``dev`` extras (Playwright). A module of the package rather than a bench/ script: it is
the same code path as ``make ui`` (:mod:`pipeline.ui`) and the browser test imports its helpers.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")  #: Debian's package (``make browser``); Playwright's own builds are not used
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1440, "height": 900}  #: CSS pixels
ASSISTANT_CLOSE = '[data-component-id="mlflow.assistant.chat_panel.close"]'  #: MLflow 3's assistant panel's X
PROMO_CLOSE = '[role=dialog] button[aria-label="Close"]'  #: the registry's first-visit dialog's X
CURVES = "sac/"  #: the policy run's charts shown: the SAC learning curves (car/, episode/, model/ are the checks)
SHOTS = ("ui_runs.png", "ui_policy_run.png", "ui_registry.png")


@dataclass(frozen=True)
class UI:
    """A running ``pipeline.ui`` and the addresses it printed."""

    base: str  #: ``http://127.0.0.1:<port>``
    experiment_id: str
    runs: str  #: the experiment's runs page
    models: str  #: its logged models
    registry: str  #: the model registry
    output: Path  #: what the command printed


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nothing listens on now."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def _parse(text: str) -> dict[str, str] | None:
    """The addresses in ``pipeline.ui``'s output, once it printed them all."""
    found = dict(re.findall(r"^\s+(runs|logged models|model registry):\s+(\S+)$", text, re.M))
    exp = re.search(r"\(experiment '[^']*', id (\d+)\)", text)
    if len(found) < 3 or not exp:
        return None
    return {"runs": found["runs"], "models": found["logged models"], "registry": found["model registry"],
            "experiment_id": exp.group(1)}


@contextmanager
def serve(root: str | Path, port: int | None = None, timeout_s: float = 300.0) -> Iterator[UI]:
    """``python -m pipeline.ui --root root`` on 127.0.0.1 until the block ends, then Ctrl-C as a user stops it;
    raises when it exits or prints no addresses within ``timeout_s`` seconds, or does not stop with status 0."""
    port = port or free_port()
    out = Path(tempfile.mkdtemp(prefix="reinvbc-ui-")) / "ui.log"
    with out.open("w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "pipeline.ui", "--root", str(root), "--port", str(port),
                                 "--timeout", str(timeout_s)], stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + timeout_s + 30
        while (pages := _parse(out.read_text())) is None:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"pipeline.ui gave no addresses (status {proc.poll()}):\n{out.read_text()[-3000:]}")
            time.sleep(0.5)
        yield UI(base=f"http://127.0.0.1:{port}", output=out, **pages)
    except BaseException:
        _stop(proc)
        raise
    if (status := _stop(proc)) != 0:
        raise RuntimeError(f"pipeline.ui did not stop cleanly on Ctrl-C (status {status}):\n{out.read_text()[-3000:]}")


def _stop(proc: subprocess.Popen, timeout_s: float = 60.0) -> int | None:
    """Ctrl-C ``pipeline.ui`` and wait up to ``timeout_s`` seconds; its exit status (None: it had to be killed)."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


@contextmanager
def browser(profile: str | Path | None = None) -> Iterator[object]:
    """A headless Chromium (Playwright ``BrowserContext``) with a fresh profile in ``profile`` (a temp folder when
    None) and a 1440 x 900 window."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="reinvbc-chromium-") as tmp, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(str(profile or tmp), executable_path=str(CHROMIUM),
                                                    args=CHROMIUM_ARGS, headless=True, viewport=VIEWPORT)
        try:
            yield ctx
        finally:
            ctx.close()


def close_assistant(page: object) -> None:
    """Close the MLflow Assistant panel that MLflow 3 opens on a first visit, when it is open."""
    button = page.locator(ASSISTANT_CLOSE)
    if button.count():
        button.first.click()
        page.wait_for_timeout(300)


def dismiss_promo(page: object, wait_ms: int = 10_000) -> None:
    """Close the "new Model Registry UI" dialog that the registry opens on a first visit (within ``wait_ms``
    milliseconds of the call), as a user would."""
    close = page.locator(PROMO_CLOSE)
    with contextlib.suppress(Exception):  # Playwright's TimeoutError: no dialog this time
        close.first.wait_for(timeout=wait_ms)
    if close.count():
        close.first.click()
        page.locator("[role=dialog]").first.wait_for(state="hidden")


def policy_run(root: Path) -> tuple[str, str]:
    """(experiment id, run id) of the newest finished train_policy seed run in ``root``'s store (its curves)."""
    import mlflow

    from pipeline import tracking

    exp = tracking.configure(root)
    runs = mlflow.search_runs([exp], "tags.stage = 'train_policy' and attributes.status = 'FINISHED'",
                              order_by=["attributes.start_time DESC"], output_format="list", max_results=100)
    seeded = [r for r in runs if "seed" in r.data.tags] or runs
    if not seeded:
        raise FileNotFoundError(f"no finished train_policy run in {root / 'mlflow.db'}: run dvc repro first")
    return exp, seeded[0].info.run_id


def _shot(page: object, path: Path) -> None:
    """Save the page as PNG at ``path``, atomically."""
    from pipeline.fileio import atomic_path

    page.wait_for_timeout(1500)  # let the charts finish drawing
    with atomic_path(path) as tmp:
        page.screenshot(path=str(tmp))
    print(f"wrote {path}")


def take(root: Path, out: Path) -> list[Path]:
    """The three screenshots of ``root``'s store, into folder ``out``."""
    from pipeline.stages.registry import REGISTERED_MODEL
    from pipeline.ui import run_url

    exp, run_id = policy_run(root)
    paths = [out / name for name in SHOTS]
    with serve(root) as ui, browser() as ctx:
        page = ctx.new_page()
        page.goto(ui.runs)
        page.get_by_role("columnheader", name="Run Name").first.wait_for(timeout=60_000)
        close_assistant(page)
        _shot(page, paths[0])
        page.goto(run_url(ui.base, exp, run_id))
        page.locator(".js-plotly-plot").first.wait_for(timeout=60_000)
        page.get_by_placeholder("Search metric charts").fill(CURVES)
        _shot(page, paths[1])
        page.goto(ui.registry)
        page.get_by_role("link", name=REGISTERED_MODEL, exact=True).wait_for(timeout=60_000)
        dismiss_promo(page)
        page.get_by_role("button", name="Model training").click()  # the bar MLflow shows first is the GenAI one
        page.get_by_role("link", name="Model registry").wait_for(timeout=60_000)
        _shot(page, paths[2])
    return paths


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.screenshots [--root R] [--out docs]``; returns the exit status."""
    from pipeline.tracking import project_root

    p = argparse.ArgumentParser(prog="python -m pipeline.screenshots", description="Screenshots of the MLflow UI "
                                "over the project's store (after dvc repro) for the docs.")
    p.add_argument("--root", type=Path, default=None, help="project folder with mlflow.db (default: the working one)")
    p.add_argument("--out", type=Path, default=Path("docs"), help="folder for the PNGs (default: %(default)s)")
    args = p.parse_args(argv)
    root = (args.root or project_root()).resolve()
    if not CHROMIUM.exists():
        print(f"screenshots: error: no {CHROMIUM}: run `make browser` (Debian package chromium)", file=sys.stderr)
        return 2
    try:
        from playwright.sync_api import Error as BrowserError
    except ImportError:
        print("screenshots: error: Playwright is missing: pip install -e '.[dev]'", file=sys.stderr)
        return 2
    try:
        take(root, args.out)
    except (FileNotFoundError, ValueError, RuntimeError, BrowserError) as exc:
        print(f"screenshots: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
