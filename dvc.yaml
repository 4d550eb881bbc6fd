# ReinVBC pipeline: collect -> decode -> train_dynamics -> train_policy -> evaluate.
# Each stage is one `reinvbc` subcommand over library code; each lists exactly the params it reads.
stages:
  collect:
    cmd: reinvbc collect --params params.yaml --out data/raw --metrics metrics/collect.json
    deps:
      - pipeline/sim
      - pipeline/canbus
      - pipeline/stages/collect.py
      - data/dbc
    params:
      - collect
    outs:
      - data/raw/${collect.campaign}
    metrics:
      - metrics/collect.json:
          cache: false

  decode:
    cmd: >-
      reinvbc decode data/raw/${collect.campaign} --out data/decoded --params params.yaml
      --metrics metrics/decode.json
    deps:
      - pipeline/canbus
      - pipeline/dataset.py
      - pipeline/stages/decode.py
      - data/dbc
      - data/raw                 # collect.campaign and decode.extra_campaigns (the iteration loop)
    params:
      - decode
    outs:
      - data/decoded
    metrics:
      - metrics/decode.json:
          cache: false

  train_dynamics:
    cmd: >-
      reinvbc train-dynamics --params params.yaml --decoded data/decoded --out data/dynamics
      --metrics metrics/dynamics.json
    deps:
      - pipeline/dynamics
      - pipeline/stages/train_dynamics.py
      - data/decoded
    params:
      - dynamics
    outs:
      - data/dynamics
    metrics:
      - metrics/dynamics.json:
          cache: false

  train_policy:
    cmd: >-
      reinvbc train-policy --params params.yaml --decoded data/decoded --dynamics data/dynamics
      --out data/policy --metrics metrics/policy.json
    deps:
      - pipeline/policy
      - pipeline/stages/train_policy.py
      - pipeline/sim
      - data/decoded
      - data/dynamics
    params:
      - policy
    outs:
      - data/policy
    metrics:
      - metrics/policy.json:
          cache: false

  evaluate:
    cmd: >-
      reinvbc evaluate --params params.yaml --policy data/policy --dynamics data/dynamics
      --signals data/dbc/signals.yaml --out data/eval --metrics metrics/evaluate.json
    deps:
      - pipeline/evaluate
      - pipeline/sim
      - pipeline/canbus
      - pipeline/dynamics
      - pipeline/plots.py
      - pipeline/stages/evaluate.py
      - data/dbc
      - data/policy
      - data/dynamics
    params:
      - evaluate
    outs:
      - data/eval
    metrics:
      - metrics/evaluate.json:
          cache: false

plots:
  - data/dynamics/horizon_errors.csv:
      x: step
      y: [causal_gru, gru_one_step, mlp_ensemble]
      title: Validation roll-out error (normalised RMSE) vs horizon
      x_label: roll-out step (20 ms)
      y_label: normalised RMSE
  - data/policy/learning_curves.csv:
      x: iteration
      y: [return, model.total, reward_speed, reward_yaw, reward_slip]
      title: SAC in the learned model - episode return (training episodes; model.total from fixed starts) and reward terms per window
      x_label: iteration (model steps of the batch)
      y_label: per-episode sum
  - sim_check:
      template: linear
      x: iteration
      y:
        data/policy/learning_curves.csv: [sim.distance_high, sim.distance_low, sim.distance_split]
      title: Simulator check (40 km/h) - braking distance of the current policy (m)
      x_label: iteration
      y_label: distance (m)
  - sac_losses:
      x: iteration
      y:
        data/policy/learning_curves.csv: [critic_loss, actor_loss, alpha, entropy]
      title: SAC critic/actor loss, temperature, entropy
      x_label: iteration
  - data/eval/robustness.csv:
      template: bar_horizontal
      x: distance_ratio
      y: case
      title: Robustness - policy distance / abs distance per variant and surface (1 = as abs)
      x_label: policy / abs braking distance
      y_label: variant / scenario
  - data/eval/reality_gap.csv:
      template: bar_horizontal
      x: distance_gap_m
      y: scenario
      title: Reality gap - policy braking distance, test track minus HIL rig (m)
      x_label: gap (m)
      y_label: scenario
  - data/eval/model_gap.csv:
      template: bar_horizontal
      x: distance_gap_m
      y: scenario
      title: Model-vs-car gap - each controller's stop in the learned model minus on the car (m)
      x_label: gap (m)
      y_label: scenario
