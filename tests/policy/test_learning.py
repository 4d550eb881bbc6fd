"""The learning test (policy-quality issue, decision 2): a short SAC run with the simulated car as its environment
raises the deterministic car objective well above the untrained actor's, on one scenario, for 3 of 3 fixed seeds.

Why it holds by construction, not by luck: the untrained actor is a known controller — its output layer starts at
zero, so every wheel's logits tie and the deterministic choice is choice 0, select-low, on all four wheels — and on
high friction select-low is the worst fixed choice there is (9.8 m; the best, slip target 0.10, stops in 6.7 m
and its objective is ~37 higher: ``bench/RESULTS.md``, "The learning test, re-measured with the new recipe").
Every slip target brakes without locking and the yaw guard keeps every choice straight, so the run only has to
learn that a harder target pays on dry asphalt: a large action gap the critic sees within a thousand iterations.
The run is the stage's loop (``train_policy``) and the stage's check, with the default profile's decisions, reward,
inputs, held decisions and SAC settings, made small (16 stops, FC(64, 64)). Measured over 8 seeds before it went
in (``python bench/learning_test.py``: 8 of 8 above the mark, ``bench/RESULTS.md``).
"""

import pytest
import torch

from pipeline.policy.act import FixedChoices, Policy, PolicyController
from pipeline.policy.check import SimCheck
from pipeline.policy.features import input_scales, state_dim
from pipeline.policy.nets import Actor
from pipeline.policy.sac import SACParams
from pipeline.policy.sim_env import SimWindowEnv
from pipeline.policy.train import PolicyTrainParams, train_policy

H = 20
SCENARIO = "high_adhesion_straight"
HIDDEN = (64, 64)
ITERATIONS = 1000
#: physical input scales (no data needed): every channel's std is its floor (``features.STD_FLOOR``)
MEAN, STD = input_scales(torch.zeros(18), torch.full((18,), 1e-3), "floored")
REWARD = {"heading_weight": 60.0, "heading_tolerance_deg": 0.75, "slip_band": (0.05, 0.3)}  #: params.yaml's
CHECK = SimCheck(40.0, (1, 2), (SCENARIO,), **REWARD)


def _untrained() -> Policy:
    return Policy(Actor(state_dim(H, True), HIDDEN), MEAN, STD, H, "slip_yaw", True)


def fixed_objectives() -> dict[int, float]:
    """The objective of each fixed choice on the check (all four wheels the same)."""
    return {c: CHECK.run(PolicyController(FixedChoices((c,) * 4, "slip_yaw")))["sim.objective"] for c in range(4)}


@pytest.fixture(scope="module")
def fixed():
    return fixed_objectives()


def test_the_untrained_actor_is_select_low_on_every_wheel_and_that_is_the_worst_fixed_choice(fixed):
    assert CHECK.policy(_untrained())["sim.objective"] == pytest.approx(fixed[0])
    # the room to learn: 28.8 since the driver's build-up is per axle (select-low -63.6, target 0.10 -34.8)
    assert fixed[0] == min(fixed.values()) and max(fixed.values()) > fixed[0] + 25.0


def short_run(seed: int) -> dict[str, float]:
    """The short run: the check's record of the trained deterministic policy (``bench/learning_test.py`` runs it
    for more seeds)."""
    p = PolicyTrainParams(envs=16, iterations=ITERATIONS, warmup_iterations=50, eval_every=ITERATIONS,
                          buffer=100_000, aug_low_kmh=0.0, aug_high_kmh=0.0, decisions="slip_yaw", aug_mode="scale",
                          input_scales="floored", heading_input=True, decision_steps=10, seed=seed, **REWARD)
    sp = SACParams(hidden=HIDDEN, gamma=0.99, tau=0.02, batch=128, init_alpha=0.2)
    env = SimWindowEnv(p.envs, H, p.h_max, seed=seed, scenarios=(SCENARIO,))
    _, recs = train_policy(env, {"obs_mean": MEAN, "obs_std": STD}, 15.5, 2.68, p, sp, CHECK.policy,
                           progress=False)
    return recs[-1]


@pytest.mark.slow  # three 20 s SAC runs; in `make test` and CI, not in `make test-fast`
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_short_run_on_the_true_dynamics_raises_the_car_objective_well_above_the_untrained_actor(fixed, seed):
    after = short_run(seed)
    best = max(fixed.values())
    # more than half of the way from the untrained actor (select-low) to the best fixed choice, safely
    assert after["sim.objective"] > fixed[0] + 0.5 * (best - fixed[0])
    assert after["sim.lockup_share"] == 0.0 and after["sim.deviation_max"] < 1.5
