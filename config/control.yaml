# The control laws (paper section 3) and the desired motions. Every choice the paper leaves open
# is a setting here; the reasoning behind each default is in docs/control.md.
control:
  # Units in which the paper's gain numbers are read (length unit in metres). Inside the code
  # everything is SI; a gain g given "per unit" acts as g / unit in SI.
  units:
    gain_length_m: 0.001          # Kp in N/mm, Kv in N s/mm (RJTSC, RJSC); PID Kp/Ki/Kd in N/mm...
    robust_length_m: 1.0          # w1 = (e_dot + S1 e) rho_1 with e_dot in m/s: eps_1 in N m/s
    adaptation_length_m: 0.001    # s = e_dot + S1 e in mm/s in the adaptation laws (13), (14)
  # Leg velocity from the leg positions the drives send (0x6064 only in the default PDO map).
  velocity_filter:
    kind: alpha_beta              # alpha_beta (critically damped tracker) | difference (filtered)
    bandwidth_hz: 150.0           # both closed-loop poles at exp(-2 pi f T)
  # Periods between a measurement and the period its command acts in, beyond the hold (cyclic
  # synchronous torque: the target latched after SYNC k acts from SYNC k+1). Used for the
  # sampled-loop limit of the robust term's layer gain (stewart_hil/control/stability.py).
  actuation_delay_cycles: 1
  # The friction estimators (fast: RJTSC; conservative: RJSC, PIDJSC) share these. A law's own
  # control.<law>.gamma1/gamma2 and velocity_bandwidth_hz (null: these) replace them for that law;
  # which wins when both are given: a value set beyond these default files (a user file, its
  # includes, --set) wins over a default, whichever key holds it; between two of the same level
  # the law's own key wins (docs/control.md, "A law's own settings").
  friction:
    velocity: desired             # desired | measured: velocity in sgn(.) and Y_dot of u1 and (13)-(14)
    sign_band_mps: 0.0005         # smooth sign sat(v / band) within +-band; 0 = hard sign
    load_range_n: [0.0, 450.0]    # leg loads covered: outer bound Omega_max and conservative set
    gamma1: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]        # Coulomb rate, N/mm (adaptation_length_m)
    gamma2: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]  # viscous rate, (N s/m) / (m/s * mm)
  rjtsc:
    # The gains `stewart-hil tune` accepted with the load change in the search (trial 38 of 60,
    # training seed 1, 4 rigs; --load-margin 100 --load-in-search; docs/tuning.md), =
    # config/tuned/rjtsc-load.yaml: they meet all six margins (gains x2, one period of delay,
    # rotor inertia x1.3 / x0.7, the 2 ms hardware period, +100 kg). The paper's gains (kp 1.5,
    # kv 0.1, s1 10, eps1 2, rho0 180 N, rho_e 1e5 N/m, layer 1.4, the shared Gamma and 150 Hz
    # filter) shipped until 25 Dec 2026; they miss the load margin by 6 % (docs/tuning.md):
    # variant RJTSC-paper in docs/results/variants.yaml.
    kp: [12.577154468050002, 12.577154468050002, 12.577154468050002, 12.577154468050002, 12.577154468050002, 12.577154468050002]  # N/mm
    kv: [0.2250745495541226, 0.2250745495541226, 0.2250745495541226, 0.2250745495541226, 0.2250745495541226, 0.2250745495541226]  # N s/mm
    s1: [44.128089351417444, 44.128089351417444, 44.128089351417444, 44.128089351417444, 44.128089351417444, 44.128089351417444]  # 1/s
    eps1: 0.13916776269679845  # N m/s (robust_length_m)
    rho0_n: 65.3108334586972  # rho_1 = rho0 + rho_e ||e|| (the paper's reading: docs/control.md)
    rho_e_n_per_m: 222138.25666041838
    load_estimate: applied        # applied: F_L = u - u_f_hat | model: eq. (19) on the nominal model
    load_filter_s: 0.05           # first-order low-pass of the applied-force load estimate
    load_min_speed_mps: 0.002     # hold the applied-force estimate while |y_dot_d| is below this
    pull_rate_per_s: 20.0         # projection branch 3: eps Gamma a = pull_rate (P(theta) - theta)
    layer_gain_fraction: 1.0109213618435773  # eps_eff = max(eps1, rho^2 / (fraction x limit))
    # RJTSC's terms, for the ablations (docs/results.md): every one on is the paper's law
    estimator: fast               # fast: bounds follow the load estimate | conservative: fixed
    nominal_dynamics: true        # M0, C0, G0 of the desired motion in u1 (eqs. 16-18, 26)
    robust_term: true             # the Lyapunov robust term u2 (eq. 27)
    velocity_bandwidth_hz: 50.5388853255476  # its own leg velocity filter (tuned with the gains)
    gamma1: [128.46205670951974, 128.46205670951974, 128.46205670951974, 128.46205670951974, 128.46205670951974, 128.46205670951974]  # its own Coulomb rate, N/mm
    gamma2: [0.1224524509939486, 0.1224524509939486, 0.1224524509939486, 0.1224524509939486, 0.1224524509939486, 0.1224524509939486]  # its own viscous rate
  rjsc:
    kp: [1.5, 1.5, 1.5, 1.5, 1.5, 1.5]        # N/mm
    kv: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]        # N s/mm
    s1: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]  # 1/s
    eps1: 2.0                     # N m/s
    rho0_n: 265.0                 # 1.5 x 92 + 125 N: gravity and dynamics inside the bound
    rho_e_n_per_m: 100000.0
    actuator_inertia: true        # include the cylinder's own reflected rotor inertia m_a y_ddot_r
    layer_gain_fraction: 1.4
    velocity_bandwidth_hz: null   # this law's leg velocity filter; null: control.velocity_filter
    gamma1: null                  # this law's adaptation rates; null: control.friction's
    gamma2: null
  pid:
    # The gains `stewart-hil tune` accepted in the load-aware re-tune (trial 57 of 60, training
    # seed 1, 4 rigs, the +100 kg load change in the search; the same procedure, cost and margins
    # as every law: docs/tuning.md), = config/tuned/pidjsc-load.yaml: they meet all six margins
    # (gains x2, one period of delay, rotor inertia x1.3 / x0.7, the 2 ms hardware period,
    # +100 kg) and beat the nominal-load tune's trial 58 (config/tuned/pidjsc.yaml, the default
    # 24-25 Dec 2026) on all 100 held-out rigs' medians (docs/results.md). The earlier
    # 800 / 10 / 10 (tools/tune_pid.py on the default rig alone) failed four of the five
    # nominal-load margins and are gone (issue 15; docs/control.md section 9). The paper's:
    # 100 / 10 / 5.
    kp: [469.83024232350346, 469.83024232350346, 469.83024232350346, 469.83024232350346, 469.83024232350346, 469.83024232350346]  # N/mm
    ki: [0.9006310219142784, 0.9006310219142784, 0.9006310219142784, 0.9006310219142784, 0.9006310219142784, 0.9006310219142784]  # N/(mm s)
    kd: [3.451371586193661, 3.451371586193661, 3.451371586193661, 3.451371586193661, 3.451371586193661, 3.451371586193661]  # N s/mm
    integral_limit_n: 1912.7357576581137  # anti-windup: |Ki integral| clamped; none when saturated
    s1: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]        # 1/s, s = e_dot + S1 e of its friction estimator
    velocity_bandwidth_hz: 191.26362660090683  # its own leg velocity filter (tuned with the gains)
    gamma1: null                  # its estimator's adaptation rates; null: control.friction's
    gamma2: null
  # Command limits: the cylinder's peak force (peak torque * 2 pi / lead) times this fraction.
  force_fraction: 1.0
  # Workspace check of a desired motion before anything moves.
  workspace:
    leg_margin_m: 0.005           # keep y_d within [leg_min_m + margin, leg_max_m - margin]
    velocity_fraction: 1.0        # of the motor's speed limit at the leg (max_speed_rpm/60 * lead)
    force_fraction: 1.0           # of the peak force, for the nominal leg force of the motion
  # Defaults of config/trajectories/*.yaml (each file may override them).
  trajectory:
    periods: 2                    # whole periods evaluated after the ramp-in
    ramp_in_s: 2.0
    ramp_out_s: 1.0
    hold_start_s: 0.2
    hold_end_s: 0.3
    envelope: quintic             # quintic (C2) | septic (C3)
