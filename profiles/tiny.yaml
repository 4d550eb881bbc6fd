# Tiny profile: a few short runs, for tests and smoke checks (seconds, not minutes).
collect:
  campaign: tiny
  scenarios: [high_adhesion_straight, split_friction_straight]
  runs_per_cell: 2
  pre_roll_s: [0.4, 0.5]
