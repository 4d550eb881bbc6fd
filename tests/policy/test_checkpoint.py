"""The policy artefact: pickle-free round trip, clear errors, the simulator adapter."""

import json

import numpy as np
import pytest
import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy, PolicyController
from pipeline.policy.features import state_dim
from pipeline.policy.nets import NETS
from tests.actors import random_actor


def _policy(h=4, hidden=(16,), net="joint"):
    torch.manual_seed(0)
    return Policy(random_actor(state_dim(h), hidden, net), torch.linspace(0, 10, 18), torch.linspace(1, 3, 18), h)


@pytest.mark.parametrize("net", NETS)
def test_round_trip_acts_the_same_and_keeps_provenance(tmp_path, net):
    pol = _policy(net=net)
    checkpoint.save(pol, tmp_path / "p", (16,), {"dataset_digest": "abc"})
    back = checkpoint.load(tmp_path / "p")
    assert back.actor.kind == net
    windows = torch.randn(64, 4, 18) * 20
    assert np.array_equal(back.act(windows), pol.act(windows))
    assert checkpoint.read_config(tmp_path / "p")["dataset_digest"] == "abc"
    # the weights file holds tensors only: it loads with weights_only=True
    state = torch.load(tmp_path / "p" / checkpoint.WEIGHTS, weights_only=True)
    assert {"obs_mean", "obs_std"} <= set(state)
    assert not list((tmp_path / "p").glob(".partial*"))
    # the same weights give the same bytes (torch.save into a file names its archive after the temp file)
    checkpoint.save(pol, tmp_path / "q", (16,), {"dataset_digest": "abc"})
    for name in (checkpoint.WEIGHTS, checkpoint.CONFIG):
        assert (tmp_path / "p" / name).read_bytes() == (tmp_path / "q" / name).read_bytes()


def test_load_errors_say_what_is_wrong(tmp_path):
    with pytest.raises(FileNotFoundError, match="no policy"):
        checkpoint.load(tmp_path)
    checkpoint.save(_policy(), tmp_path, (16,))
    doc = json.loads((tmp_path / checkpoint.CONFIG).read_text())
    (tmp_path / checkpoint.CONFIG).write_text(json.dumps({**doc, "hidden": [32]}))
    with pytest.raises(ValueError, match="do not fit"):
        checkpoint.load(tmp_path)
    (tmp_path / checkpoint.CONFIG).write_text(json.dumps({**doc, "channels": list(OBS_CHANNELS[::-1])}))
    with pytest.raises(ValueError, match="channels"):
        checkpoint.load(tmp_path)
    (tmp_path / checkpoint.CONFIG).write_text(json.dumps({**doc, "format": "other/9"}))
    with pytest.raises(ValueError, match="format"):
        checkpoint.load(tmp_path)
    (tmp_path / checkpoint.CONFIG).write_text(json.dumps({**doc, "net": "wheel"}))  # joint weights
    with pytest.raises(ValueError, match="do not fit.*net=wheel"):
        checkpoint.load(tmp_path)
    (tmp_path / checkpoint.CONFIG).write_text(json.dumps({**doc, "net": "graph"}))
    with pytest.raises(ValueError, match="unknown network kind 'graph'"):
        checkpoint.load(tmp_path)
    older = {k: v for k, v in doc.items() if k != "net"}  # written before the key existed: joint
    (tmp_path / checkpoint.CONFIG).write_text(json.dumps(older))
    assert checkpoint.load(tmp_path).actor.kind == "joint"


def test_controller_keeps_the_h_step_window_oldest_first():
    pol = _policy()
    seen = []
    pol_act = pol.act
    pol.act = lambda w, psi=None: (seen.append(np.array(w)), pol_act(w, psi))[1]
    ctl = PolicyController(pol)
    ctl.reset(np.arange(2, dtype=np.uint64))
    for k in range(6):
        codes = ctl.act(np.full((2, 18), float(k)))
        assert codes.shape == (2, 4) and codes.dtype == np.int64 and ((codes >= 0) & (codes <= 3)).all()
    assert seen[0][0, :, 0].tolist() == [0, 0, 0, 0]  # the first observation fills the window
    assert seen[-1][0, :, 0].tolist() == [2, 3, 4, 5]
