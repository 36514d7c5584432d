# training rig 2 of tuning seed 1: draw index 1073741826 (2^30 + 2) of config/uncertainty.yaml (stewart-hil tune)
rig:
  mass_kg: 36.727676600605115
  inertia_kgm2: [0.5109737462814233, 0.49222485005568506, 0.7127137368056901]
  com_offset_m: [-0.0021468544449175994, 0.013777555507647147, 0.00885981490468435]
  joint_error_m: 0.00038536625864983635
  friction:
    coulomb_offset_n: 100.76252668147289
    coulomb_load_slope: 0.19948657880595447
    viscous_ns_per_m: 129.92655289119998
    spread: [1.0757478308045298, 0.9822963395240603, 1.0072763061042511, 1.069230772549738, 0.9436512980866143,
      0.9732950200637154]
    stribeck_gain: 0.1377258356366614
    stribeck_velocity_mps: 0.002812825145897651
    noise_fraction: 0.027618928219145453
    noise_time_s: 0.30764674537956715
  rotor_inertia_factor: 1.1276221405905251
  velocity_noise_mps: 0.0009878132973500982
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  load_step: {at_s: null, mass_kg: 100.0}
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 1640578679
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
