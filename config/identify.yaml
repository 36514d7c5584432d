# The friction identification protocol (paper section 4.1): one vertical cylinder lifts and lowers
# weights at constant velocities in the drive's own velocity loop (CSV, mode 9); friction is the
# motor force minus the weight's gravity. `stewart-hil identify-friction` reads this section.
# Reasoning and sources: docs/friction-identification.md.
identify:
  node_index: 0                # the drive under test: can.node_ids[node_index]
  period_s: 0.004              # SYNC period of the protocol (whole ms: an AKD accepts it too)
  # The weight series. The paper used 23.5-26.5 kg, which spans only 29 N of load: the slope of
  # Fc(F_L) is then barely observable. 10-60 kg spans 490 N (10x wider, so a 10x smaller slope
  # error for the same point noise) and stays far inside the motor's peak force (checked).
  weights_kg: [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
  # Mass that moves with the weights besides them (rod, adaptor plate): part of the load F_L.
  moving_mass_kg: 0.0
  # true: extending the cylinder lifts the weight (weight on top, as in the paper's Fig. 4).
  extend_lifts: true
  # Speeds (magnitudes, m/s), each run as a lifting and a lowering stroke, from slow to the
  # motor's limit (3000 rpm x 5 mm = 0.25 m/s). The viscous term is the hard one: the rig's
  # Coulomb level wanders (2 %, 0.5 s) by several N while Fv v is at most ~36 N, so Fv needs
  # measuring time at both ends of the speed range: the repeats put it there. The slowest speed
  # lies in the low-speed (Stribeck) regime: measured and plotted, not fitted (fit.min_velocity_mps).
  velocities_mps: [0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.24]
  # Lift/lower pairs per speed (one count, or one per speed) and where they run: at every
  # weight (all) or at the lightest only (lightest; the others run each speed once). Fv is shared
  # by all loads and its information per second is highest where the Coulomb level (and so its
  # wander) is smallest: the lightest weight. The series of the other weights carry a and b.
  repeats: [1, 12, 1, 1, 1, 1, 1, 20]
  repeats_series: lightest
  travel:                      # leg length range the strokes stay in (cylinder: 0.65-0.95 m)
    min_m: 0.66
    max_m: 0.94
  accel_mps2: 2.0              # ramp of the velocity command at stroke start and end
  settle_s: 0.15               # after the ramp-up, before the measuring window may open
  measure_s: 2.0               # measuring window wanted per stroke (shortened by the travel)
  min_measure_s: 0.5           # refuse a stroke whose window would be shorter
  hold_s: 0.05                 # standstill between strokes
  approach_speed_mps: 0.05     # the move to the start position (not measured)
  window:                      # which samples of a stroke are "constant velocity"
    smooth_s: 0.05             # moving mean of the measured velocity for the criterion
    tol_abs_mps: 0.002         # |v_smooth - v_cmd| < tol_abs + tol_rel |v_cmd|
    tol_rel: 0.05
  fit:
    min_velocity_mps: 0.009    # points slower than this are not fitted (low-speed regime)
    confidence: 0.95           # confidence level of the reported intervals
    bound_sigma: 3.0           # moving bounds cover the fit's k-sigma prediction band
    # The bounds must hold the fit's band also at the platform's static leg load (|G1| at home,
    # ~43 N, below the lightest weight's load): the estimator uses them there.
    bounds_at_static_load: true
  limits:
    torque_fraction: 0.9       # a stroke may need at most this fraction of the peak torque
    friction_margin: 1.5       # prior friction (cylinder.friction, upper bounds) x this, for the check
    travel_guard_m: 0.005      # abort when the measured length leaves the travel by this much
    following_error_mps: 0.05  # abort when |v - v_cmd| stays above this in a cruise
  weight_change: auto          # auto: in-process rig sets the weight; prompt: ask the operator
  tpdo_timeout_s: 2.0          # the drive's TPDOs must arrive within this after each SYNC
  # The PDO map of the protocol (single node: the budget is trivial). Format as can.pdo.
  pdo:
    rpdo:
      - {number: 1, cob_base: 0x200, transmission: 1, entries: [[0x60FF, 0, 32]]}
      - {number: 2, cob_base: 0x300, transmission: 255, entries: [[0x6040, 0, 16]]}
    tpdo:
      - {number: 1, cob_base: 0x180, transmission: 1, entries: [[0x6064, 0, 32], [0x606C, 0, 32]]}
      - {number: 2, cob_base: 0x280, transmission: 1, entries: [[0x6077, 0, 16], [0x6041, 0, 16]]}
