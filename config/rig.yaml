# The virtual rig's "true" parameters: what the plant integrates. They differ from the nominal
# model on purpose (the controllers only know platform.* and cylinder.*). Sources and reasoning:
# docs/parameters.md and docs/rig.md.
rig:
  mass_kg: 28.75               # nominal 25.0 + 15 % (payload/mass uncertainty)
  inertia_kgm2: [0.52, 0.56, 0.82]   # nominal + ~15 %
  com_offset_m: [0.010, -0.006, 0.012] # centre-of-mass offset in the platform frame
  # Per-cylinder geometry error of the joints (mounting tolerance), metres, added to the nominal
  # joint positions. Zero by default.
  joint_error_m: 0.0
  friction:
    coulomb_offset_n: 94.0
    coulomb_load_slope: 0.204
    viscous_ns_per_m: 142.8
    # per-cylinder multiplicative spread of the Coulomb and viscous terms (one factor per leg)
    spread: [1.06, 0.95, 1.03, 0.92, 1.08, 0.97]
    # low-speed deviation (Stribeck-like bump, the paper's approximation error d_f):
    # F = Fc * (1 + stribeck_gain * exp(-(v / stribeck_velocity)^2)) + Fv v
    stribeck_gain: 0.15
    stribeck_velocity_mps: 0.004
    # slow random variation of the Coulomb level (fraction, 1 sigma) and its correlation time
    noise_fraction: 0.02
    noise_time_s: 0.5
  # The true reflected rotor inertia against the nominal cylinder.motor.rotor_inertia_kgm2 the
  # controllers know (rotor, coupling and screw as built): a factor on it.
  rotor_inertia_factor: 1.0
  # Sensor side of the drive: noise added to velocity actual (0x606C), m/s 1 sigma.
  velocity_noise_mps: 0.0005
  # Plant integration.
  max_substep_s: 0.00025       # fixed internal steps of at most this length per control period
  # MuJoCo integrator: Euler (semi-implicit) | implicitfast | implicit | RK4. Euler: the same
  # accuracy as implicitfast here and 20 % cheaper (docs/rig.md, "Integration").
  integrator: Euler
  # Numerics of the MuJoCo plant, not physics (docs/rig.md, "Stick-slip" and "End stops").
  engine:
    # Impedance d of the legs' friction constraint (MuJoCo solimpfriction, d_min = d_max).
    # Creep of a stuck leg under a sustained sub-breakaway force is about
    # (1 - d) / d * a0 * timeconst / 2 (a0: the acceleration the net force would give).
    friction_impedance: 0.9999
    # Impedance d of the end-stop (tendon range) constraint (solimplimit, d_min = d_max).
    stop_impedance: 0.9999
    # Time constant of both constraints (solref), in units of max_substep_s (MuJoCo needs >= 2).
    timeconst_substeps: 2.0
    stop_dampratio: 1.0          # damping ratio of the end stops (1 = no bounce)
    solver_tolerance: 1.0e-10    # MuJoCo Newton solver tolerance
    # While the six legs' velocity vector is shorter than this (all stuck, creeping), an
    # interval's substeps run in one MuJoCo call with the friction level held (exact to the creep
    # level; faster at the end of the interval, the plant redoes it substep by substep).
    stuck_velocity_mps: 2.0e-6
  # Hard end stops of the legs (mechanical), metres of leg length.
  hard_stop_min_m: 0.645
  hard_stop_max_m: 0.955
  # A load change during a run (the estimators' test, docs/results.md): at rig time at_s (s since
  # the rig's first SYNC; null: never) an extra point mass of mass_kg is put at the platform's
  # centre of mass (drives.plant.PlatformPlant.set_payload; on the single-cylinder rig: onto its
  # weight).
  load_step:
    at_s: null
    mass_kg: 100.0
  # Initial pose of the platform when the rig starts (held by friction), [m m m deg deg deg].
  initial_pose: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
  seed: 1
  # The single-cylinder friction rig (paper Fig. 4): one vertical cylinder lifting a weight.
  single:
    weight_kg: 25.0
    cylinder_index: 0          # which cylinder's friction spread it carries
    initial_length_m: 0.70
