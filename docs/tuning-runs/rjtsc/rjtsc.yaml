# Tuned RJTSC gains (stewart-hil tune, docs/tuning.md). Include with
#   stewart-hil sim --config config/tuned/rjtsc.yaml, or
#   include: tuned/rjtsc.yaml in a configuration file.
# Provenance:
#   controller: RJTSC
#   seed: 1
#   rigs: 4 training rigs (draw indices 2^30 + 0..3 of seed 1, config/uncertainty.yaml)
#   trials: 60 (Optuna TPE, multivariate; trial 43 accepted)
#   motions: roll (config/trajectories/, one period, 0.5/0.3 s ramps); pitch (config/trajectories/, one period, 0.5/0.3 s ramps); yaw (config/trajectories/, one period, 0.5/0.3 s ramps); surge (config/trajectories/, one period, 0.5/0.3 s ramps); sway (config/trajectories/, one period, 0.5/0.3 s ramps); heave (config/trajectories/, one period, 0.5/0.3 s ramps)
#   cost: 0.2738 (p90 over 24 runs of max|e|/bound + 1 x hf rms / 50 N)
#   margins met: gains_x2, delay_1_period, rotor_inertia_x1.3, rotor_inertia_x0.7, hardware_2ms
#   command: stewart-hil tune --controller RJTSC --rigs 4 --trials 60 --seed 1 --out runs/tune-rjtsc
#   date: 2026-12-24
#   code version: 607a021
#   first command: stewart-hil tune --controller RJTSC --rigs 4 --trials 40 --seed 1 --out runs/tune-rjtsc (code 389c387)
control:
  rjtsc:
    kp: [0.27072859840466906, 0.27072859840466906, 0.27072859840466906, 0.27072859840466906, 0.27072859840466906, 0.27072859840466906]
    kv: [0.6185156627161684, 0.6185156627161684, 0.6185156627161684, 0.6185156627161684, 0.6185156627161684, 0.6185156627161684]
    s1: [140.7350924523504, 140.7350924523504, 140.7350924523504, 140.7350924523504, 140.7350924523504, 140.7350924523504]
    eps1: 0.9504315067336477
    rho0_n: 38.771382321089014
    rho_e_n_per_m: 6192.469320465607
    layer_gain_fraction: 0.2515704569633621
  friction:
    gamma1: [119.03669577109021, 119.03669577109021, 119.03669577109021, 119.03669577109021, 119.03669577109021, 119.03669577109021]
    gamma2: [51072.571828095395, 51072.571828095395, 51072.571828095395, 51072.571828095395, 51072.571828095395, 51072.571828095395]
  velocity_filter: {bandwidth_hz: 118.8766853159882}
