# training rig 1 of tuning seed 1: draw index 1073741825 (2^30 + 1) of config/uncertainty.yaml (stewart-hil tune)
rig:
  mass_kg: 36.356173763944355
  inertia_kgm2: [0.6545930430312032, 0.6777193975277565, 0.6940913405680692]
  com_offset_m: [0.012297904188829586, -0.019000359251279207, 0.023866230400985913]
  joint_error_m: 0.00018056713213790987
  friction:
    coulomb_offset_n: 97.83319125086116
    coulomb_load_slope: 0.1961239676236218
    viscous_ns_per_m: 140.6876415432057
    spread: [1.0264216432241824, 1.0811987020565215, 0.9479770474844471, 1.1004221513597918, 1.0099357668171256,
      1.0953592233986782]
    stribeck_gain: 0.05699312106142694
    stribeck_velocity_mps: 0.005785659318175369
    noise_fraction: 0.0035652962457662363
    noise_time_s: 0.26940022312675127
  rotor_inertia_factor: 0.8848828861644017
  velocity_noise_mps: 0.00043909462372614377
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  load_step: {at_s: null, mass_kg: 100.0}
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 134724065
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
