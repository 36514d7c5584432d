# RJTSC with the paper's gains (Table 2 / section 4.3, read in the units of control.units:
# docs/control.md 6.2) and the settings chosen for them on the virtual rig: the shipped RJTSC
# until 25 Dec 2026, before the gains `stewart-hil tune` accepted became the defaults
# (config/control.yaml; docs/results.md, "The shipped defaults"). Rows labelled "RJTSC" in the
# stores committed before that date (docs/results/, docs/study-100/, the tunings' trial 0) are
# these. Include with
#   stewart-hil sim --config config/paper/rjtsc.yaml, or
#   include: paper/rjtsc.yaml in a configuration file.
control:
  rjtsc:
    kp: [1.5, 1.5, 1.5, 1.5, 1.5, 1.5]        # N/mm
    kv: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]        # N s/mm
    s1: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]  # 1/s
    eps1: 2.0                     # N m/s (robust_length_m)
    rho0_n: 180.0                 # rho_1 = rho0 + rho_e ||e||: 2 x the 92 N derived (docs/control.md)
    rho_e_n_per_m: 100000.0       # the Coulomb sign mismatch of a lagging leg, 2 Fc at ||e|| = 2 mm
    layer_gain_fraction: 1.4      # eps_eff = max(eps1, rho^2 / (fraction x sampled-loop limit))
    velocity_bandwidth_hz: null   # the shared control.velocity_filter (150 Hz)
    gamma1: null                  # the shared control.friction.gamma1/2 (0.5 N/mm, 10)
    gamma2: null
