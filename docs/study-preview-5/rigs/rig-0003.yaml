# rig 3 of study seed 2026 (stewart-hil campaign; config/uncertainty.yaml)
# re-run by hand: stewart-hil sim --config rig-0003.yaml --controller RJTSC --trajectory roll
rig:
  mass_kg: 23.040025533309656
  inertia_kgm2: [0.5051729225406657, 0.6139410692087204, 0.9454861529802258]
  com_offset_m: [0.00845026828965539, 0.013529865562784422, 0.02854342201929177]
  joint_error_m: 0.0004167663400022065
  friction:
    coulomb_offset_n: 96.61786715748603
    coulomb_load_slope: 0.2132687260538008
    viscous_ns_per_m: 145.04448373715445
    spread: [0.9499274976364958, 0.9806865067757325, 1.0450857687708885, 1.068792108201472, 0.9374442402530836,
      1.0729041089425584]
    stribeck_gain: 0.27372935489091815
    stribeck_velocity_mps: 0.0031377738306442495
    noise_fraction: 0.03797190497879782
    noise_time_s: 1.782677558276353
  rotor_inertia_factor: 1.2493648878976302
  velocity_noise_mps: 0.0009247481170931716
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 409693015
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
