# Paper profile: the appendix hyper-parameters (Tables "Hyper-parameters ..."); sized for a GPU.
collect:
  campaign: paper36
  controllers: [rule, random]  # the paper's 36 runs (the default adds the production ABS's)
dynamics:
  graph: gru            # the paper's four GRU modules (pinned: the default is the physics graph)
  select: open_loop     # the best validation roll-out is kept (the default: the best closed loop within 10 % of it)
  epochs: 1000
  lr: 0.0001
  m: 500
  eval_every: 10
  patience: 20
  ensemble_epochs: 200
policy:
  seeds: [0, 1, 2, 3, 4]
  envs: 256
  iterations: 100000
  eval_every: 2000
  h_max: 500
  gamma: 0.99
  tau: 0.005
  init_alpha: 0.02
  decision_steps: 1     # a new choice every 20 ms step
  recorded_share: 0.0   # the paper's Algorithm 1 trains on model roll-outs only
  decisions: valve      # the paper's action: the four valve codes per wheel
  aug_mode: shift       # v_aug added to v and w
  output: sim           # the best check score (mean distance over the friction limit), not the ABS bar
  input_scales: data    # the training data's mean/std
  heading_weight: 0.0   # the contract's reward only
  slip_band: [0.1, 0.2] # the contract's slip band
  heading_input: false  # the paper's state: the h-step window
