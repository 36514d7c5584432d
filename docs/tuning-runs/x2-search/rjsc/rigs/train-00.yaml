# training rig 0 of tuning seed 1: draw index 1073741824 (2^30 + 0) of config/uncertainty.yaml (stewart-hil tune)
rig:
  mass_kg: 26.945658249287767
  inertia_kgm2: [0.4064598089825242, 0.518374578791103, 0.9039512420055802]
  com_offset_m: [0.008906106413719934, 0.008593539251282055, 0.006513104217280739]
  joint_error_m: 0.0002584523392895254
  friction:
    coulomb_offset_n: 84.34512300519049
    coulomb_load_slope: 0.19233154099297603
    viscous_ns_per_m: 140.73493185120117
    spread: [1.1115870666380572, 1.0304635476271427, 0.9412432793370018, 0.8938537438690944, 0.918296853335612,
      0.9774796597954901]
    stribeck_gain: 0.23224065825619516
    stribeck_velocity_mps: 0.005387613190081803
    noise_fraction: 0.02831020300141512
    noise_time_s: 1.7203125885201105
  rotor_inertia_factor: 0.8735237005351354
  velocity_noise_mps: 0.0009793514084155814
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  load_step: {at_s: null, mass_kg: 100.0}
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 1145310477
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
