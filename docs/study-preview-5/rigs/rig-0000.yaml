# rig 0 of study seed 2026 (stewart-hil campaign; config/uncertainty.yaml)
# re-run by hand: stewart-hil sim --config rig-0000.yaml --controller RJTSC --trajectory roll
rig:
  mass_kg: 33.724854251607404
  inertia_kgm2: [0.4214681195068301, 0.5338063930764207, 0.718643343584645]
  com_offset_m: [0.011042377763640237, 0.004483581054507382, 0.011765920844305377]
  joint_error_m: 8.912895204025279e-05
  friction:
    coulomb_offset_n: 101.60059875208935
    coulomb_load_slope: 0.20258604850810888
    viscous_ns_per_m: 131.08837451923495
    spread: [0.9772029308082315, 0.9965638739545125, 1.0486362711804922, 0.9871856769443595, 0.8911094634985691,
      1.0425255058111318]
    stribeck_gain: 0.09038089556804503
    stribeck_velocity_mps: 0.004790525166422714
    noise_fraction: 0.03717580430123878
    noise_time_s: 0.6223546464135266
  rotor_inertia_factor: 1.1861662296515647
  velocity_noise_mps: 0.0006681545836337619
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 1110266703
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
