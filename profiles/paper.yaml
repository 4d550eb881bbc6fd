# Paper profile: the appendix hyper-parameters (Tables "Hyper-parameters ..."); sized for a GPU.
collect:
  campaign: paper36
dynamics:
  epochs: 1000
  lr: 0.0001
  m: 500
  eval_every: 10
  patience: 20
  ensemble_epochs: 200
