# ReinVBC pipeline: collect -> decode -> train_dynamics -> train_policy -> evaluate.
# Each stage is one `reinvbc` subcommand over library code; each lists exactly the params it reads.
#
# Every output is `persist: true`. DVC deletes a stage's outputs before it runs the command, unless they persist
# (dvc.org, `dvc repro`), so a stage that failed (a bad param, an exception) or was killed used to leave its
# folder and metrics gone. Persisted, they stay in place, and the stage itself replaces them only when it
# succeeds: each writes a hidden temp folder/file beside the output and swaps it in at the end
# (pipeline/fileio.py). A failed or killed stage leaves the previous good outputs byte for byte, dvc.lock is not
# updated, and `dvc status` shows the stage as changed until a run succeeds. The temps a killed stage left are
# removed at its next start (pipeline/recovery.py), and its MLflow runs marked FAILED (pipeline/tracking.py).
# The cost: DVC's run-cache skips stages with persisted outputs (dvc/stage/cache.py), so going back to an
# earlier set of params re-runs the stage instead of restoring the old outputs from the run-cache
# (`dvc checkout` after `git checkout` of dvc.lock still restores them from the cache).
# Metrics files are cached like every other output, so that `dvc push` / `dvc pull` carry them to a teammate with
# the rest (README "Running as a team"): git holds dvc.lock, the remote holds every file it names.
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
      - data/raw/${collect.campaign}:
          persist: true
    metrics:
      - metrics/collect.json:
          persist: true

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
      - data/decoded:
          persist: true
    metrics:
      - metrics/decode.json:
          persist: true

  train_dynamics:
    cmd: >-
      reinvbc train-dynamics --params params.yaml --decoded data/decoded --out data/dynamics
      --metrics metrics/dynamics.json
    deps:
      - pipeline/dynamics
      - pipeline/stages/train_dynamics.py
      - pipeline/stages/headlines.py
      - pipeline/sim/controllers   # the closed-loop check brakes with rule and abs
      - pipeline/metrics.py        # its lock-up verdicts
      - data/decoded
    params:
      - dynamics
    outs:
      - data/dynamics:
          persist: true
    metrics:
      - metrics/dynamics.json:
          persist: true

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
      - data/policy:
          persist: true
    metrics:
      - metrics/policy.json:
          persist: true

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
      - data/eval:
          persist: true
    metrics:
      - metrics/evaluate.json:
          persist: true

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
