# CiA 402 device control (0x6040 -> 0x6041), one SYNC per step, through the harness's PDOs:
# the controlword arrives in an event-driven RPDO (acts at once), the SYNC follows.
# Statusword: bit 9 remote is always set; bit 4 voltage enabled where the power stage is on;
# bit 12 "follows the command" in operation enabled in CST/CSV.
scenarios:
  - name: enable_and_disable_step_by_step
    steps:
      - desc: after boot-up the drive waits in switch on disabled, mode CST taken
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          mode_display: 10
          nmt: operational
      - desc: shutdown (transition 2)
        controlword: 0x0006  # SHUTDOWN
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: switch on (transition 3)
        controlword: 0x0007  # SWITCH ON
        expect:
          statusword: 0x0233  # SWITCHED ON
          state: SWITCHED_ON
      - desc: enable operation (transition 4)
        controlword: 0x000F  # ENABLE OPERATION
        expect:
          statusword: 0x1237  # OPERATION ENABLED, follows command
          state: OPERATION_ENABLED
      - desc: the state holds while the controlword stays
        expect: {}
      - desc: disable operation (transition 5)
        controlword: 0x0007  # DISABLE OPERATION
        expect:
          statusword: 0x0233  # SWITCHED ON
          state: SWITCHED_ON
      - desc: shutdown from switched on (transition 6)
        controlword: 0x0006  # SHUTDOWN
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: disable voltage from ready to switch on (transition 7)
        controlword: 0x0000  # DISABLE VOLTAGE
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED

  - name: enable_operation_from_ready_goes_straight_through
    steps:
      - desc: shutdown
        controlword: 0x0006  # SHUTDOWN
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: 0x000F in ready to switch on is switch on + enable operation (transitions 3 + 4)
        controlword: 0x000F  # ENABLE OPERATION
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: shutdown from operation enabled (transition 8)
        controlword: 0x0006  # SHUTDOWN
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable again, then disable voltage (transition 9)
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: disable voltage from operation enabled (transition 9)
        controlword: 0x0000  # DISABLE VOLTAGE
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED

  - name: commands_that_do_not_apply_are_ignored
    steps:
      - desc: switch on from switch on disabled does nothing
        controlword: 0x0007  # SWITCH ON
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: enable operation from switch on disabled does nothing
        controlword: 0x000F  # ENABLE OPERATION
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: quick stop from switch on disabled does nothing
        controlword: 0x0002  # QUICK STOP
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: a fault-reset edge outside FAULT resets nothing; the low bits (shutdown) act
        controlword: 0x0086  # FAULT RESET edge + SHUTDOWN bits
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: quick stop from ready to switch on (transition 7)
        controlword: 0x0002  # QUICK STOP
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: shutdown and switch on, then quick stop from switched on (transition 10)
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: switch on
        controlword: 0x0007
        expect:
          statusword: 0x0233  # SWITCHED ON
          state: SWITCHED_ON
      - desc: quick stop from switched on (transition 10)
        controlword: 0x0002  # QUICK STOP
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED

  - name: quick_stop_brakes_then_switch_on_disabled
    steps:
      - desc: enable with the leg moving up at 50 mm/s
        controlword: 0x0006
        leg_mps: 0.05
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation
        controlword: 0x000F  # ENABLE OPERATION
        expect:
          state: OPERATION_ENABLED
          statusword: 0x1237  # OPERATION ENABLED
          torque_demand: 0
      - desc: quick stop (transition 11) - the velocity loop brakes against the motion
        controlword: 0x000B  # QUICK STOP (bit 2 low)
        expect:
          statusword: 0x0217  # QUICK STOP ACTIVE
          state: QUICK_STOP_ACTIVE
          # PI on -62.83 rad/s: 0.0025 * (-62.83 - 20 * 0.0986) N m = -0.1620 N m = -193 per-mille
          torque_demand: -193
      - desc: still moving, the brake holds on
        expect:
          statusword: 0x0217  # QUICK STOP ACTIVE
          state: QUICK_STOP_ACTIVE
          # integral grows: 0.0025 * (-62.83 - 20 * 0.1973) N m = -0.1669 N m = -199 per-mille
          torque_demand: -199
      - desc: standstill reached - quick stop complete (transition 12), torque off
        leg_mps: 0.0
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          torque_demand: 0
          torque_nm: 0.0

  - name: quick_stop_ends_after_its_time_limit
    sets: [drive.quick_stop_max_s=0.005]
    steps:
      - desc: shutdown with the leg moving
        controlword: 0x0006
        leg_mps: 0.05
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: quick stop, period 1 of 4
        controlword: 0x000B  # QUICK STOP
        expect:
          statusword: 0x0217  # QUICK STOP ACTIVE
          state: QUICK_STOP_ACTIVE
      - desc: period 2
        expect:
          statusword: 0x0217  # QUICK STOP ACTIVE
          state: QUICK_STOP_ACTIVE
      - desc: period 3 (4.71 ms < 5 ms)
        expect:
          statusword: 0x0217  # QUICK STOP ACTIVE
          state: QUICK_STOP_ACTIVE
      - desc: period 4 (6.28 ms >= 5 ms) - quick stop ends although the leg still moves
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          torque_demand: 0

  - name: quick_stop_then_disable_voltage
    steps:
      - desc: shutdown with the leg moving
        controlword: 0x0006
        leg_mps: 0.05
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: quick stop
        controlword: 0x000B
        expect:
          statusword: 0x0217  # QUICK STOP ACTIVE
          state: QUICK_STOP_ACTIVE
      - desc: disable voltage ends the quick stop at once (transition 12)
        controlword: 0x0000  # DISABLE VOLTAGE
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          torque_demand: 0

  - name: fault_and_fault_reset
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation with 200 per-mille target torque
        controlword: 0x000F
        target_torque: 200
        expect:
          state: OPERATION_ENABLED
          statusword: 0x1237  # OPERATION ENABLED
          torque_demand: 200
          error_code: 0
          error_register: 0
      - desc: an injected fault - EMCY, torque off, fault bit 3
        inject_fault: 0x5530
        expect:
          emcy: [0x5530]
          statusword: 0x0208  # FAULT
          state: FAULT
          torque_demand: 0
          torque_nm: 0.0
          error_code: 0x5530
          error_register: 0x01
      - desc: the one period before the fault ran at 200, the period after at 0
        expect:
          torque_actual: 0
      - desc: enable operation is ignored in FAULT
        controlword: 0x000F  # ENABLE OPERATION
        expect:
          statusword: 0x0208  # FAULT
          state: FAULT
      - desc: fault reset on the 0 -> 1 edge of bit 7 (transition 15), EMCY error reset
        controlword: 0x0080  # FAULT RESET
        expect:
          emcy: [0x0000]
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          error_code: 0
          error_register: 0
      - desc: bit 7 held high does nothing more
        expect:
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: the drive can be enabled again
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation
        controlword: 0x000F
        expect:
          state: OPERATION_ENABLED
          statusword: 0x1237  # OPERATION ENABLED
          torque_demand: 200
          torque_nm: 0.168   # 200 per-mille of 0.84 N m
          torque_actual: 200  # the event-driven enable acted within the period just ended

  - name: fault_reset_needs_a_rising_edge
    steps:
      - desc: shutdown
        controlword: 0x0006
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: enable operation with bit 7 already high (an edge outside FAULT is ignored)
        controlword: 0x008F  # ENABLE OPERATION + bit 7
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
      - desc: a fault while bit 7 is high
        inject_fault: 0x1000
        expect:
          emcy: [0x1000]
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x1000
          error_register: 0x01
      - desc: bit 7 staying high is no edge - still FAULT
        expect:
          statusword: 0x0208  # FAULT
          state: FAULT
      - desc: bit 7 low
        controlword: 0x000F
        expect:
          statusword: 0x0208  # FAULT
          state: FAULT
      - desc: now the rising edge resets
        controlword: 0x008F  # FAULT RESET edge
        expect:
          emcy: [0x0000]
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
          error_code: 0
          error_register: 0

  - name: second_fault_while_in_fault_sends_nothing
    steps:
      - desc: a fault in switch on disabled
        inject_fault: 0x5530
        expect:
          statusword: 0x0208  # FAULT
          emcy: [0x5530]
          state: FAULT
          error_code: 0x5530
      - desc: another one while in FAULT is not raised again
        inject_fault: 0x8311
        expect:
          statusword: 0x0208  # FAULT
          state: FAULT
          error_code: 0x5530

  - name: halt_bit_holds_torque_at_zero
    steps:
      - desc: shutdown
        controlword: 0x0006
        target_torque: 300
        expect:
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
          torque_demand: 0
      - desc: enable operation - CST follows the target at once
        controlword: 0x000F
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
          torque_demand: 300
      - desc: halt (bit 8) - torque zero, still enabled
        controlword: 0x010F  # ENABLE OPERATION + HALT
        expect:
          statusword: 0x1237  # OPERATION ENABLED
          state: OPERATION_ENABLED
          torque_demand: 0
      - desc: halt released
        controlword: 0x000F
        expect:
          torque_demand: 300
