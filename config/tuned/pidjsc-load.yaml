# Tuned PIDJSC gains, the load change in the search (stewart-hil tune --load-margin 100 --load-in-search, docs/tuning.md). Include with
#   stewart-hil sim --config config/tuned/pidjsc-load.yaml, or
#   include: tuned/pidjsc-load.yaml in a configuration file.
# Provenance:
#   controller: PIDJSC
#   seed: 1
#   rigs: 4 training rigs (draw indices 2^30 + 0..3 of seed 1, config/uncertainty.yaml)
#   trials: 60 (Optuna TPE, multivariate; trial 57 accepted)
#   motions: roll (config/trajectories/, one period, 0.5/0.3 s ramps); pitch (config/trajectories/, one period, 0.5/0.3 s ramps); yaw (config/trajectories/, one period, 0.5/0.3 s ramps); surge (config/trajectories/, one period, 0.5/0.3 s ramps); sway (config/trajectories/, one period, 0.5/0.3 s ramps); heave (config/trajectories/, one period, 0.5/0.3 s ramps)
#   cost: 0.5998 (p90 over 24 runs of max|e|/bound + 1 x hf rms / 50 N)
#   margins met: gains_x2, delay_1_period, rotor_inertia_x1.3, rotor_inertia_x0.7, hardware_2ms, load_step
#   command: stewart-hil tune --controller PIDJSC --rigs 4 --trials 60 --seed 1 --out runs/tune-load-pidjsc --load-margin 100 --load-in-search
#   date: 2026-12-25
#   code version: 296261a
control:
  pid:
    kp: [469.83024232350346, 469.83024232350346, 469.83024232350346, 469.83024232350346, 469.83024232350346, 469.83024232350346]
    ki: [0.9006310219142784, 0.9006310219142784, 0.9006310219142784, 0.9006310219142784, 0.9006310219142784, 0.9006310219142784]
    kd: [3.451371586193661, 3.451371586193661, 3.451371586193661, 3.451371586193661, 3.451371586193661, 3.451371586193661]
    integral_limit_n: 1912.7357576581137
    velocity_bandwidth_hz: 191.26362660090683
