# Tiny profile: a few short runs, for tests and smoke checks (seconds, not minutes).
collect:
  campaign: tiny
  controllers: [rule, random]
  scenarios: [high_adhesion_straight, split_friction_straight]
  runs_per_cell: 2
  pre_roll_s: [0.4, 0.5]
dynamics:
  hidden: 32
  fc: [32, 32]
  epochs: 3
  m: 3
  eval_every: 1
  ensemble_members: 3
  ensemble_epochs: 2
  plots: 1
policy:
  envs: 8
  iterations: 60
  warmup_iterations: 10
  buffer: 4096
  h_max: 40
  eval_every: 30
  hidden: [32, 32]
  batch: 32
  check_seeds: [1]
evaluate:
  repetitions: 1
