# rig 4 of study seed 2026 (stewart-hil campaign; config/uncertainty.yaml)
# re-run by hand: stewart-hil sim --config rig-0004.yaml --controller RJTSC --trajectory roll
rig:
  mass_kg: 35.002334161699366
  inertia_kgm2: [0.4845125325168522, 0.627986502692145, 0.6548425058937282]
  com_offset_m: [0.014831923576620765, -0.0011199778700334874, 0.023927668892503667]
  joint_error_m: 6.419338797505891e-05
  friction:
    coulomb_offset_n: 102.26271082660026
    coulomb_load_slope: 0.19430698868350807
    viscous_ns_per_m: 147.33368481567194
    spread: [0.9518956514249706, 1.0344939855906574, 0.966291742460411, 0.9864922381042677, 0.990686580989513,
      1.1029986161964553]
    stribeck_gain: 0.28150518638550975
    stribeck_velocity_mps: 0.0027800685011882638
    noise_fraction: 0.015120218909602119
    noise_time_s: 0.23650784867945512
  rotor_inertia_factor: 0.8607754827250857
  velocity_noise_mps: 0.0005335654135104327
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 301360754
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
