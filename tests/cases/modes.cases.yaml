# Modes of operation 0x6060 -> 0x6061 and the torque each produces. Units at the edge:
# torque per-mille of the rated 0.84 N m (INTEGER16), velocity counts/s (2^20 counts per 5 mm).
# CSx semantics: a target from the synchronous RPDO acts from the SYNC after it arrived;
# 0x6077 torque actual reports the torque applied during the period that the SYNC ends.
scenarios:
  - name: cst_target_acts_one_period_late
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation in CST, no torque yet
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
          mode_display: 10
          torque_demand: 0
          torque_actual: 0
      - desc: target 100 latched, activated at this SYNC - demanded for the next period
        target_torque: 100
        expect:
          torque_demand: 100
          torque_actual: 0
          torque_nm: 0.084
      - desc: the period that just ended ran at 100
        target_torque: 250
        expect:
          torque_demand: 250
          torque_actual: 100
          torque_nm: 0.21
      - desc: negative torque
        target_torque: -250
        expect:
          torque_demand: -250
          torque_actual: 250
          torque_nm: -0.21

  - name: cst_clipped_to_max_torque
    steps:
      - desc: max torque 0x6072 defaults to the peak torque (2.76 / 0.84 N m = 3286 per-mille)
        sdo_read: {obj: 0x6072, value: 3286}
        expect:
          max_torque: 3286
      - desc: more than the peak is refused
        sdo_write: {obj: 0x6072, value: 3287, abort: 0x06090030}
        expect: {}
      - desc: limit to 500 per-mille
        sdo_write: {obj: 0x6072, value: 500}
        controlword: 0x0006
        expect:
          max_torque: 500
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable with a target above the limit
        controlword: 0x000F
        target_torque: 800
        expect:
          statusword: 0x1A37  # OPERATION ENABLED, internal limit active (bit 11)
          state: OPERATION_ENABLED
          torque_demand: 500
      - desc: below the limit the internal-limit bit clears
        target_torque: -400
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          torque_demand: -400
      - desc: clipped in the negative direction too
        target_torque: -32000
        expect:
          statusword: 0x1A37  # OPERATION ENABLED, internal limit active
          torque_demand: -500

  - name: torque_only_in_operation_enabled
    steps:
      - desc: a target in switch on disabled gives no torque
        target_torque: 300
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          torque_demand: 0
          torque_nm: 0.0
      - desc: nor in ready to switch on
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
          torque_demand: 0
      - desc: nor in switched on
        controlword: 0x0007
        expect:
          statusword: 0x0233  # SWITCHED ON
          state: SWITCHED_ON
          torque_demand: 0
      - desc: enable - the latched target applies at once (the enable came in an event RPDO)
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
          torque_demand: 300
          torque_actual: 300
          torque_nm: 0.252
      - desc: disable operation - torque off at once
        controlword: 0x0007
        expect:
          statusword: 0x0233  # SWITCHED ON
          state: SWITCHED_ON
          torque_demand: 0
          torque_actual: 0
          torque_nm: 0.0

  - name: csv_velocity_loop
    steps:
      - desc: select CSV (mode 9) and shut down
        mode: 9
        controlword: 0x0006
        expect:
          mode_display: 9
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation, target velocity 0, leg at rest - no torque
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED, follows command
          state: OPERATION_ENABLED
          torque_demand: 0
      - desc: target 1,000,000 counts/s (5.99 rad/s) - PI 0.0025 * (5.992 + 20 * 0.0094) N m
        target_velocity: 1000000
        expect:
          torque_demand: 18      # 0.01545 N m
          following_error_actual: 0
      - desc: the integral builds up while the leg does not move
        expect:
          torque_demand: 19      # 0.01592 N m
          following_error_actual: 1570   # 1e6 counts/s * 1.57 ms behind
      - desc: still building up
        expect:
          torque_demand: 20      # 0.01639 N m
          following_error_actual: 3140
      - desc: the leg reaches the target velocity - the integral holds the torque
        velocity: 1000000
        expect:
          torque_demand: 2       # P part 0, I part 0.0025 * 20 * 0.0282 rad = 0.0014 N m
          following_error_actual: 4710
      - desc: back to CST (mode 10) - the target torque (0) takes over at once
        mode: 10
        expect:
          mode_display: 10
          torque_demand: 0
          following_error_actual: 0

  - name: profile_torque_ramps_at_the_torque_slope
    steps:
      - desc: profile torque (mode 4), torque slope 0x6087 10000 per-mille/s = 15.7 per period
        mode: 4
        controlword: 0x0006
        sdo_read: {obj: 0x6087, value: 10000}
        expect:
          mode_display: 4
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation, target 0 reached
        controlword: 0x000F
        expect:
          statusword: 0x0637  # OPERATION ENABLED, target reached (bit 10)
          state: OPERATION_ENABLED
          torque_demand: 0
      - desc: target 50 - first ramp step
        target_torque: 50
        expect:
          statusword: 0x0237  # OPERATION ENABLED, ramping
          torque_demand: 16      # 15.7
      - desc: second ramp step
        expect:
          torque_demand: 31      # 31.4
      - desc: third ramp step
        expect:
          torque_demand: 47      # 47.1
      - desc: target reached
        expect:
          statusword: 0x0637  # OPERATION ENABLED, target reached
          torque_demand: 50

  - name: mode_writes_and_refusals
    pdo: false
    steps:
      - desc: the EDS default mode is 0 (no mode)
        sdo_read: {obj: 0x6061, value: 0}
        expect:
          mode_display: 0
          nmt: pre_operational
      - desc: CST is accepted and displayed at once
        sdo_write: {obj: 0x6060, value: 10}
        expect:
          mode: 10
          mode_display: 10
      - desc: CSP (8) is not supported - value range
        sdo_write: {obj: 0x6060, value: 8, abort: 0x06090030}
        expect: {}
      - desc: profile position (1) neither
        sdo_write: {obj: 0x6060, value: 1, abort: 0x06090030}
        expect: {}
      - desc: CSV is
        sdo_write: {obj: 0x6060, value: 9}
        sdo_read: {obj: 0x6061, value: 9}
        expect:
          mode: 9
          mode_display: 9
      - desc: the supported-modes word says tq, csv, cst
        sdo_read: {obj: 0x6502, value: 0x308}
        expect: {}
