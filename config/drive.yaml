# The CiA 402 drive (real or emulated): timing, watchdogs and the accepted-period rule.
# Sources: docs/drives.md (Kollmorgen AKD CANopen manual facts in the design notes).
drive:
  profile: virtual             # which entry of drive.profiles the emulator behaves as
  eds: eds/stewart_hil_emulator.eds   # relative to the config directory
  profiles:
    virtual:
      period_rule: any         # any period in [min_period_s, max_period_s]
      min_period_s: 0.0005
      max_period_s: 0.02
    akd:
      period_rule: whole_ms    # 0x60C2 accepts only whole milliseconds (AKD)
      min_period_s: 0.001
      max_period_s: 0.02
  heartbeat_producer_ms: 100   # 0x1017 of each drive
  master_heartbeat_ms: 100     # the master's heartbeat period
  heartbeat_consumer_ms: 500   # 0x1016: a drive faults when the master's heartbeat is older
  sync_timeout_periods: 10     # no SYNC / no RPDO for this many periods -> fault (real time)
  lockstep_timeout_s: 2.0      # the same watchdog in lockstep (the rig's time moves only on SYNC)
  following_error_m: 0.02      # |leg - commanded| limit in velocity mode (CSV) -> fault
  over_torque_periods: 200     # torque at the peak limit for this many periods -> fault
  # The emulator's own velocity loop (mode 9, CSV), a PI on motor speed run once per SYNC period
  # (a real AKD runs it at 16 kHz; here it sees the period-sampled, noisy velocity actual).
  # Torque = kp (w* - w) + kp ki integral(w* - w) dt, limited to 0x6072 (peak torque by default).
  # With ~25 kg reflected rotor inertia per leg (1.6e-5 kg m^2 at 5 mm lead) plus the platform's
  # share, kp 0.0025 N m s/rad is ~3900 N s/m at the leg: a crossover near 20 Hz.
  velocity_loop:
    kp_nm_s_per_rad: 0.0025
    ki_per_s: 20.0
  # Quick stop (controlword bit 2 low in operation enabled): the drive brakes with its velocity
  # loop to standstill, then goes to switch on disabled (CiA 402 quick stop option code 2).
  quick_stop_standstill_mps: 0.005   # leg speed below which the quick stop is complete
  quick_stop_max_s: 0.5              # ... or after this long at the latest
