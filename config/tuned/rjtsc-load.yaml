# Tuned RJTSC gains, the load change in the search (stewart-hil tune --load-margin 100 --load-in-search, docs/tuning.md). Include with
#   stewart-hil sim --config config/tuned/rjtsc-load.yaml, or
#   include: tuned/rjtsc-load.yaml in a configuration file.
# Provenance:
#   controller: RJTSC
#   seed: 1
#   rigs: 4 training rigs (draw indices 2^30 + 0..3 of seed 1, config/uncertainty.yaml)
#   trials: 60 (Optuna TPE, multivariate; trial 38 accepted)
#   motions: roll (config/trajectories/, one period, 0.5/0.3 s ramps); pitch (config/trajectories/, one period, 0.5/0.3 s ramps); yaw (config/trajectories/, one period, 0.5/0.3 s ramps); surge (config/trajectories/, one period, 0.5/0.3 s ramps); sway (config/trajectories/, one period, 0.5/0.3 s ramps); heave (config/trajectories/, one period, 0.5/0.3 s ramps)
#   cost: 0.9428 (p90 over 24 runs of max|e|/bound + 1 x hf rms / 50 N)
#   margins met: gains_x2, delay_1_period, rotor_inertia_x1.3, rotor_inertia_x0.7, hardware_2ms, load_step
#   command: stewart-hil tune --controller RJTSC --rigs 4 --trials 60 --seed 1 --out runs/tune-load-rjtsc --load-margin 100 --load-in-search
#   date: 2026-12-24
#   code version: 37797c9
control:
  rjtsc:
    kp: [12.577154468050002, 12.577154468050002, 12.577154468050002, 12.577154468050002, 12.577154468050002, 12.577154468050002]
    kv: [0.2250745495541226, 0.2250745495541226, 0.2250745495541226, 0.2250745495541226, 0.2250745495541226, 0.2250745495541226]
    s1: [44.128089351417444, 44.128089351417444, 44.128089351417444, 44.128089351417444, 44.128089351417444, 44.128089351417444]
    eps1: 0.13916776269679845
    rho0_n: 65.3108334586972
    rho_e_n_per_m: 222138.25666041838
    layer_gain_fraction: 1.0109213618435773
  friction:
    gamma1: [128.46205670951974, 128.46205670951974, 128.46205670951974, 128.46205670951974, 128.46205670951974, 128.46205670951974]
    gamma2: [0.1224524509939486, 0.1224524509939486, 0.1224524509939486, 0.1224524509939486, 0.1224524509939486, 0.1224524509939486]
  velocity_filter: {bandwidth_hz: 50.5388853255476}
