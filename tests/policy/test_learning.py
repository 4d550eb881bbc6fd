"""SAC learns: a short run with the simulated car as its environment (split friction at 40 km/h, the default
profile's design: slip decisions, heading term and input) raises the deterministic policy's objective on the car
well above the untrained actor's, for each of three fixed seeds.

This replaces "a short run on a tiny dataset improves the model return" (withdrawn: the model hardly tells
policies apart). The margin and the seeds were measured first over SEEDS_MEASURED seeds (``bench/RESULTS.md``,
"The learning test"), so the test is not a coin toss.
"""

import pytest
import torch

from pipeline.policy.act import Policy
from pipeline.policy.check import SimCheck
from pipeline.policy.features import input_scales, state_dim
from pipeline.policy.nets import Actor
from pipeline.policy.sac import SACParams
from pipeline.policy.sim_env import SimWindowEnv
from pipeline.policy.train import PolicyTrainParams, train_policy

H = 20
SCENARIO = ("split_friction_straight",)
HEADING_WEIGHT, TOLERANCE_DEG = 60.0, 0.5  #: the default profile's heading term
ITERATIONS = 600
MARGIN = 100.0  #: required gain of the car objective (reward units; measured gains: bench/RESULTS.md)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_short_run_on_the_true_dynamics_beats_the_untrained_actor_on_the_car(seed):
    torch.set_num_threads(1)
    mean, std = input_scales(torch.zeros(18), torch.ones(18), "floored")
    check = SimCheck(40.0, (1, 2), SCENARIO, heading_weight=HEADING_WEIGHT, heading_tolerance_deg=TOLERANCE_DEG)
    torch.manual_seed(seed)
    before = check.policy(Policy(Actor(state_dim(H, True), (64, 64)), mean, std, H, "slip", True))
    p = PolicyTrainParams(envs=16, iterations=ITERATIONS, warmup_iterations=20, buffer=20_000, h_max=200,
                          aug_low_kmh=0.0, aug_high_kmh=0.0, eval_every=ITERATIONS, decisions="slip",
                          aug_mode="scale", input_scales="floored", heading_weight=HEADING_WEIGHT,
                          heading_tolerance_deg=TOLERANCE_DEG, heading_input=True,
                          seed=seed)
    _, recs = train_policy(SimWindowEnv(16, H, 200, seed=seed, scenarios=SCENARIO),
                           {"obs_mean": torch.zeros(18), "obs_std": torch.ones(18)}, 15.5, 2.68, p,
                           SACParams(hidden=(64, 64), batch=128), check.policy, progress=False)
    after = recs[-1]
    assert after["sim.objective"] > before["sim.objective"] + MARGIN, (before, after)
