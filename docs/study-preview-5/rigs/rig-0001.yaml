# rig 1 of study seed 2026 (stewart-hil campaign; config/uncertainty.yaml)
# re-run by hand: stewart-hil sim --config rig-0001.yaml --controller RJTSC --trajectory roll
rig:
  mass_kg: 35.730856811374686
  inertia_kgm2: [0.5397884132034504, 0.6039245836708613, 0.8362847001048851]
  com_offset_m: [-0.0043825657860624735, 0.0019757788115488395, 0.025775553751748857]
  joint_error_m: 0.00015035964991726042
  friction:
    coulomb_offset_n: 105.81168862245273
    coulomb_load_slope: 0.20594553017424422
    viscous_ns_per_m: 152.39514259923095
    spread: [0.9250468241486007, 1.0934895434005207, 1.0370511488185146, 0.8854193333265906, 0.9428253801936958,
      0.9983392760458731]
    stribeck_gain: 0.2923098609621621
    stribeck_velocity_mps: 0.003211555230200854
    noise_fraction: 0.011294071777404891
    noise_time_s: 0.5078236342372765
  rotor_inertia_factor: 0.9866306831505604
  velocity_noise_mps: 0.0005276724669966877
  max_substep_s: 0.00025
  integrator: Euler
  engine: {friction_impedance: 0.9999, stop_impedance: 0.9999, timeconst_substeps: 2.0, stop_dampratio: 1.0,
    solver_tolerance: 1.0e-10, stuck_velocity_mps: 2.0e-06}
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 497232811
  single: {weight_kg: 25.0, cylinder_index: 0, initial_length_m: 0.7}
