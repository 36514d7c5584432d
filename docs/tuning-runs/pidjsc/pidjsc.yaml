# Tuned PIDJSC gains (stewart-hil tune, docs/tuning.md). Include with
#   stewart-hil sim --config config/tuned/pidjsc.yaml, or
#   include: tuned/pidjsc.yaml in a configuration file.
# Provenance:
#   controller: PIDJSC
#   seed: 1
#   rigs: 4 training rigs (draw indices 2^30 + 0..3 of seed 1, config/uncertainty.yaml)
#   trials: 60 (Optuna TPE, multivariate; trial 58 accepted)
#   motions: roll (config/trajectories/, one period, 0.5/0.3 s ramps); pitch (config/trajectories/, one period, 0.5/0.3 s ramps); yaw (config/trajectories/, one period, 0.5/0.3 s ramps); surge (config/trajectories/, one period, 0.5/0.3 s ramps); sway (config/trajectories/, one period, 0.5/0.3 s ramps); heave (config/trajectories/, one period, 0.5/0.3 s ramps)
#   cost: 0.8569 (p90 over 24 runs of max|e|/bound + 1 x hf rms / 50 N)
#   margins met: gains_x2, delay_1_period, rotor_inertia_x1.3, rotor_inertia_x0.7, hardware_2ms
#   command: stewart-hil tune --controller PIDJSC --rigs 4 --trials 60 --seed 1 --out runs/tune-pidjsc
#   date: 2026-12-24
#   code version: 607a021
#   first command: stewart-hil tune --controller PIDJSC --rigs 4 --trials 40 --seed 1 --out runs/tune-pidjsc (code bf81b24)
control:
  pid:
    kp: [332.68063615497533, 332.68063615497533, 332.68063615497533, 332.68063615497533, 332.68063615497533, 332.68063615497533]
    ki: [0.8243230732187187, 0.8243230732187187, 0.8243230732187187, 0.8243230732187187, 0.8243230732187187, 0.8243230732187187]
    kd: [2.2296636687318396, 2.2296636687318396, 2.2296636687318396, 2.2296636687318396, 2.2296636687318396, 2.2296636687318396]
    integral_limit_n: 1890.2404720791528
  velocity_filter: {bandwidth_hz: 130.1797089231729}
