# training rig 3 of tuning seed 1: draw index 1073741827 (2^30 + 3) of config/uncertainty.yaml (stewart-hil tune)
rig:
  mass_kg: 31.71129664806972
  inertia_kgm2: [0.6711179027355206, 0.7081128648538244, 0.689497246138447]
  com_offset_m: [-0.01264654514179901, 0.003757237002646678, 0.028100919510524014]
  joint_error_m: 0.0002597661403160093
  friction:
    coulomb_offset_n: 97.65134663864522
    coulomb_load_slope: 0.21524186460299857
    viscous_ns_per_m: 142.52899395071753
    spread: [1.0929566712618768, 1.0887050234751292, 1.0113113880628182, 1.0835302324046299, 0.9330100752002187,
      0.9396766841961381]
    stribeck_gain: 0.07466800105374809
    stribeck_velocity_mps: 0.00787511725799766
    noise_fraction: 0.01435041534262923
    noise_time_s: 0.4147357758927622
  rotor_inertia_factor: 1.1905628589831556
  velocity_noise_mps: 0.0008035182349934701
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  load_step: {at_s: null, mass_kg: 100.0}
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 858787793
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
