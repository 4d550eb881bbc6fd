"""Which checkpoint training keeps: the best open loop, or (``select: closed_loop``) the best closed-loop check
among the validations whose open loop is within the tolerance of the best."""

import copy
import math

import pytest
import torch

from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.train import TrainParams, pick, train

SMALL = ModelConfig(8, 16, (16,), 0.0)
NAN, INF = math.nan, math.inf


def test_pick_takes_the_best_check_within_the_open_loop_tolerance():
    scores, checks = [1.0, 0.95, 1.2, 1.04], [0.1, 0.3, 0.01, 0.2]
    assert pick(scores, checks, 0.1) == 0  # 1.2 has the best check but is 26 % worse than the best open loop
    assert pick(scores, checks, 0.0) == 1  # no tolerance: the best open loop
    assert pick(scores, checks, 0.3) == 2
    assert pick([1.0, 0.98], [0.2, 0.2], 0.1) == 1  # a tie of checks: the better open loop
    assert pick([1.0, 1.0], [0.2, 0.2], 0.1) == 0  # and then the earlier


def test_pick_survives_what_a_diverged_model_or_an_empty_check_gives():
    assert pick([1.0, 0.95], [INF, INF], 0.1) == 1  # nothing to check on: the best open loop
    assert pick([NAN, 1.0, 1.05], [0.0, 0.5, 0.1], 0.1) == 2  # a nan score is the worst, not the bound
    assert pick([1.0, 1.0], [NAN, 0.5], 0.1) == 1  # a nan check never wins
    assert pick([NAN, INF], [0.1, 0.1], 0.1) is None  # no finite score: keep what training started from


@pytest.mark.parametrize("select", ["open_loop", "closed_loop"])
def test_training_keeps_the_checkpoint_the_selection_names(episodes, norm, seeded, select):
    tr, _ = episodes
    scores, checks = iter([3.0, 2.0, 2.1, 2.5]), iter([0.5, 0.4, 0.1, INF])
    states, asked = [], []

    def validate(m):
        states.append(copy.deepcopy(m.state_dict()))
        return next(scores)

    def check(m):
        asked.append(len(states))
        return next(checks)

    p = TrainParams(epochs=8, m=2, lr=3e-3, eval_every=2, patience=10, select=select, select_tolerance=0.1)
    model, hist = train(DynamicsModel(SMALL, norm), tr, p, validate, progress=False, check=check)
    want = 2 if select == "closed_loop" else 1  # 2.1 is within 10 % of 2.0 and has the better check
    for k, v in model.state_dict().items():
        assert torch.equal(v, states[want][k]), k
    assert not all(torch.equal(v, states[3][k]) for k, v in model.state_dict().items())  # training moved it
    assert [i for i, r in enumerate(hist) if r.get("kept")] == [2 * want + 1]  # validations at epochs 1, 3, 5, 7
    if select == "closed_loop":
        assert asked == [1, 2, 3, 4]
        assert [r.get("val_closed_loop_error") for r in hist[1::2]] == [0.5, 0.4, 0.1, None]  # inf is not logged
    else:
        assert asked == [] and all("val_closed_loop_error" not in r for r in hist)
