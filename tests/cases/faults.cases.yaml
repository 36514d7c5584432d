# Faults as the drive raises them: EMCY (0x80 + node, error code + 0x1001 + manufacturer bytes),
# torque off at once, FAULT in the statusword until a fault reset. Default watchdog: real time,
# drive.sync_timeout_periods 10 periods of the 0x60C2 period (1.57 ms).
scenarios:
  - name: sync_timeout_in_real_time
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation with torque
        controlword: 0x000F
        target_torque: 100
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
          torque_demand: 100
      - desc: the SYNC stops - 15.6 ms later (< 10 x 1.57 ms) the drive is still enabled
        sync: false
        dt: 0.0156
        expect: {}
      - desc: 15.8 ms after the last SYNC - SYNC timeout, EMCY 0x8700, torque off
        sync: false
        dt: 0.0002
        expect:
          emcy: [0x8700]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8700
          error_register: 0x21   # generic + device profile
          torque_demand: 0
          torque_nm: 0.0
      - desc: SYNC again - the fault stays until a reset
        controlword: 0x0000
        expect: {}
      - desc: fault reset
        controlword: 0x0080
        expect:
          emcy: [0x0000]
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          error_code: 0
          error_register: 0

  - name: no_sync_watchdog_outside_operation_enabled
    steps:
      - desc: switched on (no torque)
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: switch on
        controlword: 0x0007
        expect:
          statusword: 0x0233  # SWITCHED ON
          state: SWITCHED_ON
      - desc: a second without SYNC does not matter
        sync: false
        dt: 1.0
        expect: {}

  - name: sync_timeout_in_lockstep
    sets: [run.lockstep=true]
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: in lockstep a slow master is fine - 1.9 s without SYNC (< lockstep_timeout_s 2 s)
        sync: false
        dt: 1.9
        expect: {}
      - desc: the next SYNC restarts the watchdog
        expect: {}
      - desc: another 1.99 s
        sync: false
        dt: 1.99
        expect: {}
      - desc: 2.01 s after the last SYNC - SYNC timeout
        sync: false
        dt: 0.02
        expect:
          emcy: [0x8700]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8700

  - name: rpdo_timeout
    sets: [drive.sync_timeout_periods=3]
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: one SYNC without the synchronous RPDO
        rpdo: false
        expect: {}
      - desc: two
        rpdo: false
        expect: {}
      - desc: an RPDO restarts the count
        expect: {}
      - desc: one
        rpdo: false
        expect: {}
      - desc: two
        rpdo: false
        expect: {}
      - desc: three SYNCs without RPDO - RPDO timeout 0x8250
        rpdo: false
        expect:
          emcy: [0x8250]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8250
          error_register: 0x11   # generic + communication

  - name: heartbeat_consumer_timeout
    steps:
      - desc: the master's first heartbeat starts the consumer (500 ms)
        heartbeat: true
        sync: false
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: 499 ms later all is well
        sync: false
        dt: 0.499
        expect: {}
      - desc: 501 ms after the heartbeat - heartbeat error 0x8130, fault in any state
        sync: false
        dt: 0.002
        expect:
          emcy: [0x8130]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8130
          error_register: 0x11
      - desc: fault reset
        controlword: 0x0080
        sync: false
        expect:
          emcy: [0x0000]
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          error_code: 0
          error_register: 0
      - desc: monitoring waits for the next heartbeat - no new fault
        sync: false
        dt: 2.0
        expect: {}
      - desc: heartbeats keep it alive
        heartbeat: true
        sync: false
        dt: 0.4
        expect: {}
      - desc: heartbeat
        heartbeat: true
        sync: false
        dt: 0.4
        expect: {}

  - name: position_limit_high
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable with torque
        controlword: 0x000F
        target_torque: 100
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: the leg at 0.949 m is inside the soft limits (0.65 .. 0.95 m)
        leg_m: 0.949
        expect: {}
      - desc: the leg beyond 0.95 m - position limit 0x8612, torque off
        leg_m: 0.951
        expect:
          emcy: [0x8612]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8612
          torque_demand: 0

  - name: position_limit_low_and_only_with_torque
    steps:
      - desc: below 0.65 m without torque is no fault (the drive is not moving it)
        leg_m: 0.6495
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enabling there faults at the first SYNC
        controlword: 0x000F
        expect:
          emcy: [0x8612]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8612

  - name: following_error_in_csv
    sets: [drive.following_error_m=0.00001]   # 2097 counts
    steps:
      - desc: CSV, shutdown
        mode: 9
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: target 1e6 counts/s while the leg is stuck
        target_velocity: 1000000
        expect:
          following_error_actual: 0
      - desc: 1570 counts behind, inside the window
        expect:
          following_error_actual: 1570
      - desc: 3140 counts behind - following error 0x8611
        expect:
          emcy: [0x8611]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8611
          following_error_actual: 3140
          torque_demand: 0

  - name: over_torque
    sets: [drive.over_torque_periods=3]
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: peak torque demanded (3286 per-mille) - internal limit
        target_torque: 3286
        expect:
          statusword: 0x1A37  # OPERATION ENABLED, internal limit active
          torque_demand: 3286
      - desc: one period at the peak
        expect: {}
      - desc: a period below the peak resets the count
        target_torque: 3000
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          torque_demand: 3000
      - desc: back at the peak
        target_torque: 3286
        expect:
          statusword: 0x1A37  # OPERATION ENABLED, internal limit active
          torque_demand: 3286
      - desc: period 1 at the peak
        expect: {}
      - desc: period 2 at the peak
        expect: {}
      - desc: period 3 at the peak - over-torque 0x8311
        expect:
          emcy: [0x8311]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8311
          error_register: 0x21
          torque_demand: 0

  - name: emcy_history_in_0x1003
    steps:
      - desc: no errors yet
        sdo_read: {obj: 0x1003, sub: 0, value: 0}
        expect: {}
      - desc: a fault
        inject_fault: 0x8311
        expect:
          emcy: [0x8311]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x8311
      - desc: it is in the history
        sdo_read: {obj: 0x1003, sub: 1, value: 0x8311}
        expect: {}
      - desc: the count is 1
        sdo_read: {obj: 0x1003, sub: 0, value: 1}
        expect: {}
      - desc: only 0 may be written to sub 0
        sdo_write: {obj: 0x1003, sub: 0, value: 1, abort: 0x06090030}
        expect: {}
      - desc: clear
        sdo_write: {obj: 0x1003, sub: 0, value: 0}
        sdo_read: {obj: 0x1003, sub: 1, value: 0}
        expect: {}
      - desc: the fault by SDO (manufacturer object 0x2001) while already in FAULT changes nothing
        sdo_write: {obj: 0x2001, value: 0x1234}
        expect:
          error_code: 0x8311
