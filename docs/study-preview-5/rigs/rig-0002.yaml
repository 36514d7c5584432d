# rig 2 of study seed 2026 (stewart-hil campaign; config/uncertainty.yaml)
# re-run by hand: stewart-hil sim --config rig-0002.yaml --controller RJTSC --trajectory roll
rig:
  mass_kg: 26.727463222934322
  inertia_kgm2: [0.6409226034453569, 0.6582814337703478, 0.965969354426597]
  com_offset_m: [0.010334082459765019, 0.005494069727153536, 0.003624384912151734]
  joint_error_m: 0.000445216721774551
  friction:
    coulomb_offset_n: 97.3031281492822
    coulomb_load_slope: 0.2134499472515168
    viscous_ns_per_m: 133.90544752281187
    spread: [0.8621795353740023, 1.0544580463793554, 1.0001823983479938, 0.9791473124586041, 0.9672141706847349,
      0.9849357392558897]
    stribeck_gain: 0.28702595137825765
    stribeck_velocity_mps: 0.005792894781049595
    noise_fraction: 0.01584627977101478
    noise_time_s: 1.777507603762539
  rotor_inertia_factor: 1.2186740841001766
  velocity_noise_mps: 0.0006045323956161178
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 1679954802
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
