"""A real MLflow UI (``python -m pipeline.ui``) over a temp store, driven by headless Chromium: the printed runs
address shows the runs table (not MLflow 3's GenAI landing), a run shows its ``/``-grouped metric charts, the
registry shows the registered model and its alias. Skipped only where Debian's chromium is not installed."""

from __future__ import annotations

import re

import mlflow
import mlflow.pyfunc
import pytest
from mlflow.entities import Metric

from pipeline import tracking
from pipeline.screenshots import CHROMIUM, browser, dismiss_promo, serve
from pipeline.ui import port_free

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not CHROMIUM.exists(), reason=f"{CHROMIUM} is not installed (`make browser`, as root, "
                                                               "installs Debian's chromium)")]

MODEL, ALIAS, STEPS = "reinvbc-policy", "champion", 200
GROUPS = {"sac": ["critic_loss", "actor_loss"], "eval": ["return"]}  #: metric names: group/name
WAIT_MS = 60_000  #: the first page of a cold server on two cores takes up to ~25 s


class Doubler(mlflow.pyfunc.PythonModel):
    """A stand-in policy: twice its input."""

    _skip_type_hint_validation = True  # MLflow's switch for its "add type hints" warning

    def predict(self, context, model_input, params=None):
        return [2 * x for x in model_input]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A project folder with a collect run, a train_policy run with ``/``-grouped curves at many steps, and the
    policy registered as version 1 of ``reinvbc-policy`` with alias ``champion``."""
    root = tmp_path_factory.mktemp("ui") / "proj"
    previous = mlflow.get_tracking_uri()
    try:
        exp = tracking.configure(root)
        with mlflow.start_run(experiment_id=exp, run_name="collect", tags={"stage": "collect"}):
            mlflow.log_metrics({"campaign/n_runs": 8, "campaign/n_frames": 12345})
        with mlflow.start_run(experiment_id=exp, run_name="train_policy", tags={"stage": "train_policy"}) as run:
            mlflow.log_params({"policy.iterations": STEPS, "policy.seed": 0})
            metrics = [Metric(f"{g}/{n}", (1 + i) ** -0.5 * (k + 1), 1_700_000_000_000 + i, i)
                       for i in range(STEPS) for g, names in GROUPS.items() for k, n in enumerate(names)]
            mlflow.MlflowClient().log_batch(run.info.run_id, metrics=metrics)
            mlflow.pyfunc.log_model(name="policy", python_model=Doubler(), registered_model_name=MODEL,
                                    pip_requirements=[])
        mlflow.MlflowClient().set_registered_model_alias(MODEL, ALIAS, "1")
    finally:
        mlflow.set_tracking_uri(previous)
    return root, exp, run.info.run_id


@pytest.fixture(scope="module")
def ui(store):
    """``python -m pipeline.ui`` over the store; after the module, it must stop on Ctrl-C and free its port."""
    root, _, _ = store
    with serve(root, timeout_s=300) as running:
        yield running
    port = int(running.base.rsplit(":", 1)[1])
    assert port_free("127.0.0.1", port), "the MLflow server still holds its port after Ctrl-C"


@pytest.fixture(scope="module")
def page(ui):
    """One headless Chromium tab with a fresh profile (no remembered workflow choice)."""
    from playwright.sync_api import expect

    expect.set_options(timeout=WAIT_MS)
    with browser() as ctx:
        tab = ctx.new_page()
        tab.set_default_timeout(WAIT_MS)
        yield tab


def test_the_printed_addresses_are_the_model_training_pages(ui, store):
    _, exp, _ = store
    assert ui.experiment_id == exp
    assert ui.runs == f"{ui.base}/#/experiments/{exp}/runs?workflowType=machine_learning"
    assert ui.registry == f"{ui.base}/#/models"
    text = ui.output.read_text()
    assert "'Runs'" in text and "'Models'" in text and "'Model registry'" in text


def test_the_runs_address_shows_the_runs_table_not_the_genai_landing(page, ui):
    from playwright.sync_api import expect

    page.goto(ui.runs)
    expect(page.get_by_role("columnheader", name="Run Name").first).to_be_visible()
    for name in ("train_policy", "collect"):
        expect(page.get_by_role("link", name=name, exact=True)).to_be_visible()
    expect(page.get_by_text("matching runs")).to_be_visible()
    body = page.inner_text("body")
    assert "Send your first trace" not in body and "Training runs" not in body


def test_a_run_shows_its_metric_charts_grouped_by_prefix(page, ui, store):
    from playwright.sync_api import expect

    _, exp, run_id = store
    page.goto(ui.runs)
    page.get_by_role("link", name="train_policy", exact=True).click()
    expect(page).to_have_url(re.compile(f"/experiments/{exp}/runs/{run_id}"))
    page.get_by_role("tab", name="Model metrics").click()
    for group, names in GROUPS.items():
        expect(page.get_by_text(group, exact=True)).to_be_visible()
        for name in names:
            expect(page.get_by_text(f"train_policy ({group}/{name})")).to_be_visible()
    expect(page.locator(".js-plotly-plot")).to_have_count(sum(map(len, GROUPS.values())))
    assert page.get_by_text("Step", exact=True).count() >= 3  # curves over steps, not single values


def test_the_registry_shows_the_model_and_its_alias(page, ui):
    from playwright.sync_api import expect

    page.goto(ui.registry)
    link = page.get_by_role("link", name=MODEL, exact=True)
    expect(link).to_be_visible()
    dismiss_promo(page)
    expect(page.get_by_text(f"@ {ALIAS}")).to_be_visible()
    link.click()
    expect(page.get_by_role("link", name="Version 1", exact=True)).to_be_visible()
