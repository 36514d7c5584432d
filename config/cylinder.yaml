# The electric cylinder (screw + nut + servo motor), nominal values. Sources: docs/parameters.md.
cylinder:
  screw_lead_m: 0.005          # P, ball/roller screw lead
  nut_diameter_m: 0.016        # D, screw nominal diameter (eq. 1)
  motor:
    rated_torque_nm: 0.84      # AKM22E class, continuous stall torque
    peak_torque_nm: 2.76       # AKM22E class, peak torque
    rotor_inertia_kgm2: 1.6e-5 # AKM22 class rotor + coupling
    max_speed_rpm: 3000.0      # speed limit used for leg-velocity checks (0.25 m/s at 5 mm)
  encoder_counts_per_rev: 1048576   # 2^20, AKD default position resolution
  # Leg length when the drive's position actual (0x6064) reads 0 counts: the homing offset.
  length_at_zero_counts_m: 0.65
  # Friction law of the cylinder (eqs. 2, 3): Fc = coulomb_offset + coulomb_load_slope * F_L,
  # viscous Fv. Paper section 4.1. This is the nominal (identified) law the controllers start from;
  # the rig's true friction is under rig.friction. `stewart-hil identify-friction` writes a file
  # with exactly these keys that can be included here.
  friction:
    coulomb_offset_n: 94.0
    coulomb_load_slope: 0.204
    viscous_ns_per_m: 142.8
    bounds:
      coulomb_slope_lo: 0.19   # paper section 4.1: [94 + 0.19 F_L, 94 + 0.22 F_L]
      coulomb_slope_hi: 0.22
      viscous_lo_ns_per_m: 100.0
      viscous_hi_ns_per_m: 200.0
    fit: {}                    # statistics of an identification (friction.yaml): free-form
    # Optional per-leg laws (per-cylinder identification, `identify-friction --cylinders all`):
    # empty = the law above for every leg; else exactly one entry per can.node_ids, in that
    # order, each {coulomb_offset_n, coulomb_load_slope, viscous_ns_per_m, bounds: {the four
    # keys above}}. When given, the controllers use these (fair start and both estimators' sets
    # per leg) and the law above is only the summary across legs (docs/control.md).
    legs: []
