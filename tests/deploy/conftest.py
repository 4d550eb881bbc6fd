"""A small real policy (h = 20, normalised on recorded data), registered in a real MLflow registry (sqlite in a temp
dir) and pulled from it into a verified bundle, shared by the deploy tests."""

import shutil
from pathlib import Path

import mlflow
import numpy as np
import pytest
import torch

from pipeline import tracking
from pipeline.contract import OBS_CHANNELS, WHEELS
from pipeline.deploy.pull import pull, recorded_states
from pipeline.deploy.registry import NotPromotedWarning
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy
from pipeline.policy.features import PER_STEP, state_dim
from pipeline.policy.nets import Actor
from pipeline.stages.train_policy import log_and_register
from tests.conftest import SIGNALS

H = 20


def slip_band_policy(mean: torch.Tensor, std: torch.Tensor, lo: float = 3.0, hi: float = 6.0, k: float = 4.0
                     ) -> Policy:
    """A hand-set actor (exact, no training) implementing a slip-band rule on the newest sample: per wheel
    ``d = v - w`` (km/h) -> increase below ``lo``, hold between, decrease above ``hi``, never code 3. ReLU pairs
    carry ``d`` through the hidden layers (``d = relu(d) - relu(-d)``). It brakes without locking, so SIL runs
    compare a closed loop that behaves like a controller."""
    actor = Actor(state_dim(H), (8, 8))
    lin = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    iv, last = OBS_CHANNELS.index("v"), (H - 1) * PER_STEP  # the newest step's normalised channels
    with torch.no_grad():
        for m in lin:
            m.weight.zero_()
            m.bias.zero_()
        for i, w in enumerate(WHEELS):
            iw = OBS_CHANNELS.index(f"w_{w}")
            for sign, unit in ((1.0, 2 * i), (-1.0, 2 * i + 1)):  # d = (x_v std_v + mean_v) - (x_w std_w + mean_w)
                lin[0].weight[unit, last + iv] = sign * std[iv]
                lin[0].weight[unit, last + iw] = -sign * std[iw]
                lin[0].bias[unit] = sign * (mean[iv] - mean[iw])
        lin[1].weight.copy_(torch.eye(8))
        for i in range(len(WHEELS)):
            d = torch.zeros(8)
            d[2 * i], d[2 * i + 1] = 1.0, -1.0
            lin[2].weight[4 * i + 1], lin[2].bias[4 * i + 1] = -k * d, k * lo  # increase: -k (d - lo)
            lin[2].weight[4 * i + 2], lin[2].bias[4 * i + 2] = k * d, -k * hi  # decrease: k (d - hi)
            lin[2].bias[4 * i + 3] = -1e3  # no_control: never
    return Policy(actor.eval(), mean, std, H)


def fixed_choice_policy(choice: tuple[int, int, int, int], decisions: str = "slip_yaw") -> Policy:
    """A real :class:`Policy` (exportable, unlike ``act.FixedChoices``) whose actor makes one fixed choice per wheel
    whatever the window: zero weights, the chosen logit's bias 1. Its actor takes no heading input, so with
    ``slip_yaw`` only the yaw guard takes the heading error (the default profile without ``heading_input``)."""
    actor = Actor(state_dim(H), (8,))
    with torch.no_grad():
        for i, c in enumerate(choice):
            actor.output_layer.bias[4 * i + c] = 1.0
    return Policy(actor.eval(), torch.zeros(len(OBS_CHANNELS)), torch.ones(len(OBS_CHANNELS)), H, decisions)


@pytest.fixture(scope="session")
def policy(episodes):
    """The slip-band policy, normalised on the recorded training episodes."""
    train = episodes[0]
    valid = torch.cat([train.obs[i, : int(n)] for i, n in enumerate(train.length)])
    return slip_band_policy(valid.mean(0), valid.std(0) + 1e-3)


@pytest.fixture(scope="session")
def states(dataset, episodes):
    return recorded_states(dataset, H, 2000)


_TEMPLATE: list[Path] = []  #: an empty, initialised MLflow store, made once per session


def fresh_store(root: Path, tmp_path_factory) -> Path:
    """``root`` with an empty MLflow store (``mlflow.db``), a copy of one initialised once per session (creating
    its tables takes several seconds)."""
    if not _TEMPLATE:
        db = tmp_path_factory.mktemp("mlflow_template") / "mlflow.db"
        mlflow.MlflowClient(tracking_uri=f"sqlite:///{db}").search_experiments()
        _TEMPLATE.append(db)
    shutil.copy(_TEMPLATE[0], root / "mlflow.db")
    return root


@pytest.fixture
def mlflow_home(tmp_path, monkeypatch, tmp_path_factory) -> Path:
    """``tests/conftest.py``'s temporary MLflow root, its store copied from the session's template."""
    monkeypatch.setenv("REINVBC_HOME", str(tmp_path))
    return fresh_store(tmp_path, tmp_path_factory)


def register(root: Path, policy: Policy, hidden: tuple[int, ...] = (8, 8)) -> int:
    """``policy`` saved under ``root`` and registered as a new version of ``reinvbc-policy`` in the MLflow store at
    ``root``, as ``train_policy`` registers (``log_and_register``: the weights' hashes as version tags)."""
    folder = checkpoint.save(policy, root / "policy", hidden, {"dataset_digest": "abc"})
    with tracking.stage_run("train_policy", {}, root=root):
        return log_and_register(folder, policy, {"dynamics_run_id": "dyn123", "dataset_digest": "abc"})


@pytest.fixture(scope="session")
def registry(tmp_path_factory, policy, dataset, states) -> Path:
    """The root of a registry holding the slip-band policy, and ``root/bundle`` pulled from it (on ``states``)."""
    root = fresh_store(tmp_path_factory.mktemp("registry"), tmp_path_factory)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("REINVBC_HOME", str(root))
        version = register(root, policy)
        with pytest.warns(NotPromotedWarning, match="promotion: never evaluated"):  # no evaluate ran here
            pull(root / "bundle", None, version, dataset, SIGNALS, len(states), force=True)
    return root


@pytest.fixture(scope="session")
def bundle(registry) -> Path:
    return registry / "bundle"


@pytest.fixture(autouse=True)
def _trace_to_the_registry(request, monkeypatch):
    """A test of the pulled bundle runs where its registry is (``REINVBC_HOME``), as `reinvbc control` in the
    project's folder does: the controller traces the bundle to its registered version."""
    if "bundle" in request.fixturenames:
        monkeypatch.setenv("REINVBC_HOME", str(request.getfixturevalue("registry")))


def window_batch(n=5, seed=0):
    return np.random.default_rng(seed).normal(size=(n, H, len(OBS_CHANNELS))).astype(np.float32)
