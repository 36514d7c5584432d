# Tuned RJSC gains (stewart-hil tune, docs/tuning.md). Include with
#   stewart-hil sim --config config/tuned/rjsc.yaml, or
#   include: tuned/rjsc.yaml in a configuration file.
# Provenance:
#   controller: RJSC
#   seed: 1
#   rigs: 4 training rigs (draw indices 2^30 + 0..3 of seed 1, config/uncertainty.yaml)
#   trials: 60 (Optuna TPE, multivariate; trial 57 accepted)
#   motions: roll (config/trajectories/, one period, 0.5/0.3 s ramps); pitch (config/trajectories/, one period, 0.5/0.3 s ramps); yaw (config/trajectories/, one period, 0.5/0.3 s ramps); surge (config/trajectories/, one period, 0.5/0.3 s ramps); sway (config/trajectories/, one period, 0.5/0.3 s ramps); heave (config/trajectories/, one period, 0.5/0.3 s ramps)
#   cost: 0.9674 (p90 over 24 runs of max|e|/bound + 1 x hf rms / 50 N)
#   margins met: gains_x2, delay_1_period, rotor_inertia_x1.3, rotor_inertia_x0.7, hardware_2ms
#   command: stewart-hil tune --controller RJSC --rigs 4 --trials 60 --seed 1 --out runs/tune-rjsc
#   date: 2026-12-24
#   code version: 607a021
#   first command: stewart-hil tune --controller RJSC --rigs 4 --trials 40 --seed 1 --out runs/tune-rjsc (code bf81b24)
control:
  rjsc:
    kp: [2.166670415610534, 2.166670415610534, 2.166670415610534, 2.166670415610534, 2.166670415610534, 2.166670415610534]
    kv: [0.11440211655554443, 0.11440211655554443, 0.11440211655554443, 0.11440211655554443, 0.11440211655554443, 0.11440211655554443]
    s1: [56.754871584811, 56.754871584811, 56.754871584811, 56.754871584811, 56.754871584811, 56.754871584811]
    eps1: 0.9867293978714065
    rho0_n: 73.12961575877381
    rho_e_n_per_m: 167526.45900175325
    layer_gain_fraction: 0.46527898336723417
  friction:
    gamma1: [0.20434398936449547, 0.20434398936449547, 0.20434398936449547, 0.20434398936449547, 0.20434398936449547, 0.20434398936449547]
    gamma2: [0.1839348670800877, 0.1839348670800877, 0.1839348670800877, 0.1839348670800877, 0.1839348670800877, 0.1839348670800877]
  velocity_filter: {bandwidth_hz: 559.9568550369543}
