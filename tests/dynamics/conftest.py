"""A small decoded dataset made with the simulator, shared by the dynamics tests."""

import pytest
import torch

from pipeline.canbus.build import build_dataset
from pipeline.canbus.corpus import find_logs
from pipeline.cli import main
from pipeline.dynamics.data import Normaliser, load_split
from tests.conftest import SIGNALS


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    raw = tmp_path_factory.mktemp("dyn_raw")
    runs = [("high_adhesion_straight", "rule"), ("low_adhesion_straight", "random"),
            ("split_friction_straight", "rule"), ("high_adhesion_straight", "random")]
    for i, (sc, c) in enumerate(runs):
        assert main(["simulate", "--scenario", sc, "--speed", "40", "--seed", str(i), "--controller", c,
                     "--log", str(raw / f"{c}_{i}.blf")]) == 0
    out = tmp_path_factory.mktemp("dyn") / "decoded"
    build_dataset(find_logs([raw]), out, SIGNALS, workers=1, progress=False, root=raw)
    return out


@pytest.fixture(scope="session")
def episodes(dataset):
    # the CLI's run sheets say split "test"; use every episode as training data here
    import pandas as pd

    from pipeline.dataset import MANIFEST

    man = pd.read_parquet(dataset / MANIFEST)
    man["split"] = ["train", "train", "train", "val"]
    man.to_parquet(dataset / MANIFEST)
    return load_split(dataset, "train"), load_split(dataset, "val")


@pytest.fixture(scope="session")
def norm(episodes):
    return Normaliser.fit(episodes[0]).state()


@pytest.fixture
def seeded():
    torch.manual_seed(0)
