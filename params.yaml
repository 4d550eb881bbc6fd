# ReinVBC parameters, grouped by stage: each DVC stage lists exactly the keys it reads.
# Profiles (profiles/*.yaml) overlay these values: `reinvbc params --profile tiny --write params.yaml`.
collect:
  campaign: abs54              # folder under data/raw/ (paper profile: paper36)
  controllers: [rule, random, abs]  # the paper's data-collection policies and the production ABS (paper: [rule,
                               #   random]; also random_hold[_all]; bench/RESULTS.md "The grid a step late")
  scenarios: [high_adhesion_straight, low_adhesion_straight, split_friction_straight]
  runs_per_cell: 6             # per controller x surface: 5 train + 1 validation (54 runs; the paper's 36)
  val_runs_per_cell: 1
  speed_kmh: 40.0              # braking speed of data collection
  speed_jitter_kmh: 1.5        # run-to-run variation (uniform +-)
  pedal_force_n: [420.0, 560.0]
  mu_scale: [0.95, 1.05]       # friction level of the day
  pre_roll_s: [0.8, 1.2]       # logged cruising before brake onset
  track: test_track            # test_track (asphalt / wet basalt) or hil_rig (concrete / ice)
  seed: 7
  log_format: blf              # blf | asc | log | trc | csv
  start_time: "2026-06-01T09:00:00+00:00"
  noise_scale: 1.0             # sensor noise multiplier
  fault_drop: 0.0              # bus faults per frame (for testing the decoder)
  fault_bad_checksum: 0.0
decode:
  signals: data/dbc/signals.yaml  # names the DBC; set `dbc:` to override
  pre_roll_s: 0.5              # grid samples kept before brake onset (>= the model's h = 20 steps)
  post_roll_s: 0.2             # kept after standstill
  brake_on_n: 30.0             # brake onset: pedal force rises above (N)
  brake_off_n: 15.0            # release: falls below (N)
  v_eps_kmh: 1.0               # standstill
  segment: applications        # applications: brake applications to standstill; whole: each log as gap-free
                               #   segments (checking a logger / map / car; not for training); `decode --whole-log`
  min_segment_s: 1.0           # whole: shortest segment kept (s)
  grid_offset_ms: 9.0          # grid instants this long after each valve command frame: a row holds the command and the samples
                               #   it was decided from (-1: just before the frame, 10 ms older; docs/can.md)
  workers: 2                   # logs decoded in parallel
  val_share: 0.1667            # validation share for logs without a run sheet (hash-assigned)
  strict: false                # fail when any log is quarantined
  extra_campaigns: []          # iteration loop: campaigns beside collect.campaign in data/raw (`reinvbc iterate`)
  limits:                      # quality gate: rates above these quarantine a log
    max_checksum_error_rate: 0.02
    max_counter_error_rate: 0.05
    max_dlc_error_rate: 0.02
    max_out_of_range_rate: 0.01
    max_backwards_s: 0.001
    max_gap_periods: 3
dynamics:
  h: 20                        # stacked observations (paper: 20)
  hidden: 128                  # GRU width per module (paper: 128)
  fc: [128, 128]               # head layers (paper: FC(128, 128))
  dropout: 0.1
  latent: 0                    # per-episode latent (surface unknown at onset); 0 = the paper's model (bench/RESULTS.md)
  graph: physics               # physics = hydraulics, wheels, speed, yaw as equations; gru = the paper's four GRU modules (bench/RESULTS.md)
  substeps: 5                  # physics graph only: sub-steps of its equations per 20 ms step
  sensor_lag: true             # physics graph only: speed sensors read late, the roll-out carries the car's speeds (bench/RESULTS.md)
  worlds: surface              # physics graph only: run = a free friction level per run; surface = one world and tyre shape per recorded surface
  world_spread: 0.1            # surface worlds only: a run's friction level within exp(+-0.1) of its surface's
  pitch: true                  # physics graph only: the wheel loads follow the body's pitch, the accelerometer tilts (bench/RESULTS.md)
  valve_delay: true            # physics graph only: a valve code acts a fitted share of a step late (bench/RESULTS.md)
  car:                         # physics graph only: the car's data sheet (known wheel, brake, load, resistance gains; docs/can.md);
    brake_gain_nm_per_mpa: [250.0, 100.0]  #   null: fitted. The test car's; put your car's here
    cg_height_m: 0.62
    cg_to_front_m: 1.1
    drag_area_m2: 0.95
    front_roll_share: 0.55
    mass_kg: 1630.0
    rolling_radius_m: 0.35
    rolling_resistance: 0.012
    steering_ratio: 15.5
    track_m: 1.58
    wheel_inertia_kgm2: [1.4, 1.2]
    wheelbase_m: 2.68
    yaw_inertia_kgm2: 2750.0
  coupled: true                # physics graph only: the body brakes with the tyre force after the wheels' sub-step (bench/RESULTS.md)
  planar: true                 # physics graph only, with car: the body slides and spins in the plane (bench/RESULTS.md)
  materials: {split: [high, low]}  # surface worlds only: a surface's road materials per side (bench/RESULTS.md)
  timing: {ground_speed_ms: 16.0, wheels_ms: 6.0, valve_ms: 7.0}  # physics graph only: where the fitted lags start, ms after the pressure readings (bench/bus_timing.py)
  kl_weight: 30.0              # latent only: weight of its KL term (1 = the ELBO)
  epochs: 30                   # paper profile: 1000
  batch: 128
  lr: 0.001                    # paper: 1e-4 over 1000 epochs; 1e-3 converges in the CPU budget
  m: 64                        # longest roll-out in training (paper: 500); 16 ranked controllers wrongly
  curriculum: 0.4              # horizon grows 1 -> m over this share of the epochs
  grad_clip: 1.0
  eval_every: 3                # epochs between validation roll-outs (best model kept)
  patience: 4
  select: closed_loop          # the model kept: open_loop = best validation roll-out (paper); closed_loop = best
                               #   closed loop from the onset against the recorded rule/abs runs, within
  select_tolerance: 0.1        #   this share of the best roll-out error (bench/RESULTS.md)
  seed: 11
  baselines: true              # also train the MLP ensemble and the one-step GRU, and compare
  ensemble_members: 7
  ensemble_epochs: 30
  ensemble_lr: 0.001
  device: auto                 # cuda when available
  threads: 2
  plots: 6
policy:
  seeds: [3]                   # one policy per seed (paper profile: 5); curves show mean +- SE across seeds
  envs: 64                     # model episodes rolled out side by side
  iterations: 9000             # model steps of the whole batch (one SAC update each after the warm-up)
  updates_per_iteration: 1
  n_step: 1                    # rewards summed per critic target (1 = the paper's one-step SAC)
  decision_steps: 10           # roll-outs hold each sampled choice 10 steps (0.2 s), one transition (paper: 1)
  decisions: slip_yaw          # a choice is a per-wheel slip target turned into valve codes, yaw-guarded (paper: valve)
  aug_mode: scale              # speed augmentation scales v and w together: slip-preserving (paper: shift)
  input_scales: floored        # policy input std floored at physical scales: curves stay a few units (paper: data)
  heading_weight: 60.0         # reward: - w * max(0, |heading error| - tol) (rad) beside the contract's (paper: 0)
  heading_tolerance_deg: 0.75  # the heading error that term leaves free (paper: no term)
  slip_band: [0.05, 0.3]       # the training reward's slip band (contract, paper: [0.1, 0.2])
  heading_input: true          # the policy also sees that heading error, integrated since brake onset (paper: no)
  recorded_share: 0.0          # share of each SAC batch from the recorded braking steps (valve decisions only)
  warmup_iterations: 50        # uniform random valve codes first
  buffer: 200000
  h_max: 400                   # H_max: steps per model episode (full length: a stop takes 60-200)
  aug_low_kmh: -10.0           # speed augmentation range [l_aug, h_aug] added to v and w
  aug_high_kmh: 60.0
  eval_every: 750              # iterations per logged window (and simulator check)
  hidden: [256, 256]           # actor and critics FC(256, 256)
  net: joint                   # joint: one MLP over the state (paper); wheel: one network shared by the 4 wheels
  gamma: 0.99                  # per 20 ms step: 0.90 per held decision, ~2 s seen (a stop takes 1.2-3 s)
  tau: 0.02                    # paper 0.005 (paper profile)
  lr: 0.0003
  batch: 256
  target_entropy_fraction: 0.3 # target entropy = fraction * log(256)
  init_alpha: 0.2              # a held decision sums 10 steps of reward: the temperature starts 10x higher
  steering_ratio: 15.5         # N_s of the car (reward's expected yaw rate)
  wheelbase_m: 2.68
  check_speed_kmh: 40.0        # simulator check: the 3 in-distribution scenarios at this speed
  check_seeds: [1, 2, 3, 4, 5]  # noise seeds of the check: the worst of 5 runs, as the ABS bar counts
  output: bar                  # the policy written to data/policy: best by the ABS bar on the check (bar), best check score (sim) or model return
  model_sample: false
  device: auto
  threads: 2
evaluate:
  repetitions: 5               # noise seeds per scenario and controller (paper: 5)
  seed: 21
  track: test_track            # test_track (asphalt / wet basalt) or hil_rig (concrete / ice)
  max_deviation_deg: 1.5       # promotion gate: deviation in every scenario
  reality_gap: true            # the OOD suite on the other platform too (HIL rig vs test track)
  model_gap: true              # the policy's, abs's and rule's episodes in the learned model, from the car's start windows
  robustness: true             # in-distribution suite: mass +300 kg, mu -15/+15 %, delay 20/40 ms, noise x2
  log_campaign: true           # the policy's in-distribution runs as raw CAN logs (data/eval/campaign)
  log_format: blf
