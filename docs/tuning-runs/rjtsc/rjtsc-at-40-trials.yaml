# Tuned RJTSC gains (stewart-hil tune, docs/tuning.md). Include with
#   stewart-hil sim --config config/tuned/rjtsc.yaml, or
#   include: tuned/rjtsc.yaml in a configuration file.
# Provenance:
#   controller: RJTSC
#   seed: 1
#   rigs: 4 training rigs (draw indices 2^30 + 0..3 of seed 1, config/uncertainty.yaml)
#   trials: 40 (Optuna TPE, multivariate; trial 33 accepted)
#   motions: roll (config/trajectories/, one period, 0.5/0.3 s ramps); pitch (config/trajectories/, one period, 0.5/0.3 s ramps); yaw (config/trajectories/, one period, 0.5/0.3 s ramps); surge (config/trajectories/, one period, 0.5/0.3 s ramps); sway (config/trajectories/, one period, 0.5/0.3 s ramps); heave (config/trajectories/, one period, 0.5/0.3 s ramps)
#   cost: 0.2832 (p90 over 24 runs of max|e|/bound + 1 x hf rms / 50 N)
#   margins met: gains_x2, delay_1_period, rotor_inertia_x1.3, rotor_inertia_x0.7, hardware_2ms
#   command: stewart-hil tune --controller RJTSC --rigs 4 --trials 40 --seed 1 --out runs/tune-rjtsc
#   date: 2026-12-18
#   code version: 389c387
control:
  rjtsc:
    kp: [1.132784908971283, 1.132784908971283, 1.132784908971283, 1.132784908971283, 1.132784908971283, 1.132784908971283]
    kv: [0.1628790440548534, 0.1628790440548534, 0.1628790440548534, 0.1628790440548534, 0.1628790440548534, 0.1628790440548534]
    s1: [103.7105408411324, 103.7105408411324, 103.7105408411324, 103.7105408411324, 103.7105408411324, 103.7105408411324]
    eps1: 0.6957298568096902
    rho0_n: 44.17292368591817
    rho_e_n_per_m: 8305.549912643119
    layer_gain_fraction: 0.3934417194689207
  friction:
    gamma1: [122.9460975217391, 122.9460975217391, 122.9460975217391, 122.9460975217391, 122.9460975217391, 122.9460975217391]
    gamma2: [37665.84415311061, 37665.84415311061, 37665.84415311061, 37665.84415311061, 37665.84415311061, 37665.84415311061]
  velocity_filter: {bandwidth_hz: 92.24260178163526}
