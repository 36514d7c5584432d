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
