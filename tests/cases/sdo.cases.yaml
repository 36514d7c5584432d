# The SDO server: expedited transfers and the abort codes a drive answers (CiA 301 7.2.4.3.17).
# No PDOs, NMT pre-operational, no SYNC: every step is one request and its answer.
scenarios:
  - name: identity_says_emulator
    pdo: false
    steps:
      - desc: device type 0x1000 is a CiA 402 servo drive
        sdo_read: {obj: 0x1000, value: 0x00020192}
        expect:
          nmt: pre_operational
          statusword: 0x0240  # SWITCH ON DISABLED
          state: SWITCH_ON_DISABLED
      - desc: vendor id "SHIL" (not a CiA-assigned vendor)
        sdo_read: {obj: 0x1018, sub: 1, value: 0x5348494C}
        expect: {}
      - desc: product code "AKD"
        sdo_read: {obj: 0x1018, sub: 2, value: 0x00414B44}
        expect: {}
      - desc: serial number from the node id
        sdo_read: {obj: 0x1018, sub: 4, value: 0x53480005}
        expect: {}
      - desc: identity has 4 sub-indices
        sdo_read: {obj: 0x1018, sub: 0, value: 4}
        expect: {}
      - desc: motor rated torque 0x6076 in mN m from the configuration
        sdo_read: {obj: 0x6076, value: 840}
        expect: {}
      - desc: software position limits from platform.geometry (0.65 m = 0 counts, 0.95 m)
        sdo_read: {obj: 0x607D, sub: 1, value: 0}
        expect: {}
      - desc: max limit 0.30 m above it, floor(0.30 / (0.005 / 2^20)) in float arithmetic
        sdo_read: {obj: 0x607D, sub: 2, value: 62914559}
        expect: {}

  - name: aborts
    pdo: false
    steps:
      - desc: unknown object - 0x06020000
        sdo_read: {obj: 0x2100, abort: 0x06020000}
        expect: {}
      - desc: unknown object on write - 0x06020000
        sdo_write: {obj: 0x5FFF, data: "01", abort: 0x06020000}
        expect: {}
      - desc: a sub-index the identity record does not have - 0x06090011
        sdo_read: {obj: 0x1018, sub: 7, abort: 0x06090011}
        expect: {}
      - desc: a sub-index of a plain variable - 0x06090011
        sdo_read: {obj: 0x6040, sub: 1, abort: 0x06090011}
        expect: {}
      - desc: wrong size, 4 bytes to the UNSIGNED16 controlword - 0x06070010
        sdo_write: {obj: 0x6040, data: "06000000", abort: 0x06070010}
        expect: {}
      - desc: wrong size, 1 byte to the INTEGER16 target torque - 0x06070010
        sdo_write: {obj: 0x6071, data: "64", abort: 0x06070010}
        expect: {}
      - desc: the statusword is read-only - 0x06010002
        sdo_write: {obj: 0x6041, value: 0x0027, abort: 0x06010002}
        expect: {}
      - desc: a constant (0x1008 device name) - 0x06010002
        sdo_write: {obj: 0x1008, data: "41424344", abort: 0x06010002}
        expect: {}
      - desc: identity is read-only - 0x06010002
        sdo_write: {obj: 0x1018, sub: 1, value: 1, abort: 0x06010002}
        expect: {}
      - desc: reading the write-only fault injection object - 0x06010001
        sdo_read: {obj: 0x2001, abort: 0x06010001}
        expect: {}
      - desc: out of range, 0x6072 max torque above the peak - 0x06090030
        sdo_write: {obj: 0x6072, value: 4000, abort: 0x06090030}
        expect: {}
      - desc: out of range, 9 mapping entries - 0x06090030
        sdo_write: {obj: 0x1A01, sub: 0, value: 9, abort: 0x06090030}
        expect: {}
      - desc: out of range, interpolation index -7 (EDS limits -6 .. 0) - 0x06090030
        sdo_write: {obj: 0x60C2, sub: 2, value: -7, abort: 0x06090030}
        expect: {}
      - desc: the controlword written the right way is accepted
        sdo_write: {obj: 0x6040, value: 0x0006}
        expect:
          controlword: 0x0006
          statusword: 0x0231  # READY TO SWITCH ON
          state: READY_TO_SWITCH_ON
      - desc: nothing was counted as malformed
        expect:
          bad_length_frames: 0
          unknown_frames: 0

  - name: bad_commands_and_frames
    pdo: false
    steps:
      - desc: block upload initiate (ccs 5) is not supported - 0x05040001
        frame: {id: 0x605, data: "a000100000000000", answer: "80 0010 00 01000405"}
        sdo_read: {obj: 0x1000, value: 0x00020192}
        expect: {}
      - desc: an upload segment with no transfer in progress - 0x05040001
        frame: {id: 0x605, data: "6000000000000000", answer: "80 0000 00 01000405"}
        expect: {}
      - desc: an unknown command specifier (ccs 7) - 0x05040001
        frame: {id: 0x605, data: "e000100000000000", answer: "80 0010 00 01000405"}
        expect: {}
      - desc: a download segment with no transfer in progress - 0x05040001
        frame: {id: 0x605, data: "0000000000000000", answer: "80 0000 00 01000405"}
        expect: {}
      - desc: an abort from the client gets no answer
        frame: {id: 0x605, data: "8000100000000000"}
        expect: {}
      - desc: an SDO frame of 7 bytes is counted and ignored (no answer)
        frame: {id: 0x605, data: "40001000000000"}
        expect:
          bad_length_frames: 1
      - desc: a frame nobody listens to is counted and ignored
        frame: {id: 0x123, data: "01"}
        expect:
          unknown_frames: 1
      - desc: an NMT frame of 1 byte is counted and ignored
        frame: {id: 0x000, data: "01"}
        expect:
          bad_length_frames: 2
          nmt: pre_operational
      - desc: the server still answers
        sdo_read: {obj: 0x1001, value: 0}
        expect: {}

  - name: pdo_configuration_rules
    pdo: false
    steps:
      - desc: TPDO1 is valid by default (statusword); its mapping cannot change - 0x08000022
        sdo_write: {obj: 0x1A00, sub: 1, value: 0x60640020, abort: 0x08000022}
        expect: {}
      - desc: nor its entry count - 0x08000022
        sdo_write: {obj: 0x1A00, sub: 0, value: 0, abort: 0x08000022}
        expect: {}
      - desc: nor its COB-ID while valid - 0x06090030
        sdo_write: {obj: 0x1800, sub: 1, value: 0x40000195, abort: 0x06090030}
        expect: {}
      - desc: invalidate TPDO1 (bit 31)
        sdo_write: {obj: 0x1800, sub: 1, value: 0xC0000185}
        expect: {}
      - desc: entries still locked while sub 0 is not 0 - 0x08000022
        sdo_write: {obj: 0x1A00, sub: 1, value: 0x60640020, abort: 0x08000022}
        expect: {}
      - desc: sub 0 = 0
        sdo_write: {obj: 0x1A00, sub: 0, value: 0}
        expect: {}
      - desc: a non-mappable object (0x1008) - 0x06040041
        sdo_write: {obj: 0x1A00, sub: 1, value: 0x10080020, abort: 0x06040041}
        expect: {}
      - desc: an object that does not exist - 0x06040041
        sdo_write: {obj: 0x1A00, sub: 1, value: 0x21000020, abort: 0x06040041}
        expect: {}
      - desc: the wrong bit length for 0x6064 - 0x06040043
        sdo_write: {obj: 0x1A00, sub: 1, value: 0x60640010, abort: 0x06040043}
        expect: {}
      - desc: three 32-bit entries are fine one by one
        sdo_write: {obj: 0x1A00, sub: 1, value: 0x60640020}
        expect: {}
      - desc: entry 2
        sdo_write: {obj: 0x1A00, sub: 2, value: 0x606C0020}
        expect: {}
      - desc: entry 3
        sdo_write: {obj: 0x1A00, sub: 3, value: 0x60F40020}
        expect: {}
      - desc: but 96 bits do not fit a PDO - 0x06040042
        sdo_write: {obj: 0x1A00, sub: 0, value: 3, abort: 0x06040042}
        expect: {}
      - desc: 64 bits do
        sdo_write: {obj: 0x1A00, sub: 0, value: 2}
        expect: {}
      - desc: transmission type 252 (RTR) is not supported - 0x06090030
        sdo_write: {obj: 0x1800, sub: 2, value: 252, abort: 0x06090030}
        expect: {}
      - desc: type 1 is
        sdo_write: {obj: 0x1800, sub: 2, value: 1}
        expect: {}
      - desc: a restricted COB-ID (0x701, heartbeat) - 0x06090030
        sdo_write: {obj: 0x1800, sub: 1, value: 0x00000701, abort: 0x06090030}
        expect: {}
      - desc: 29-bit identifiers are not supported - 0x06090030
        sdo_write: {obj: 0x1800, sub: 1, value: 0x20000185, abort: 0x06090030}
        expect: {}
      - desc: valid again on 0x185
        sdo_write: {obj: 0x1800, sub: 1, value: 0x00000185}
        sdo_read: {obj: 0x1800, sub: 1, value: 0x00000185}
        expect: {}
      - desc: an RPDO on the SYNC COB-ID 0x080 would collide - 0x06090030
        sdo_write: {obj: 0x1401, sub: 1, value: 0x00000080, abort: 0x06090030}
        expect: {}
      - desc: nor on the drive's own EMCY COB-ID - 0x06090030
        sdo_write: {obj: 0x1401, sub: 1, value: 0x00000085, abort: 0x06090030}
        expect: {}
      - desc: an RPDO cannot map a read-only object (statusword) - 0x06040041
        sdo_write: {obj: 0x1601, sub: 1, value: 0x60410010, abort: 0x06040041}
        expect: {}
      - desc: an RPDO maps the target torque
        sdo_write: {obj: 0x1601, sub: 1, value: 0x60710010}
        expect: {}

  - name: interpolation_period_virtual_profile
    pdo: false
    steps:
      - desc: the EDS default is 1 ms (1 x 10^-3 s)
        sdo_read: {obj: 0x60C2, sub: 1, value: 1}
        expect: {}
      - desc: index -3
        sdo_read: {obj: 0x60C2, sub: 2, value: -3}
        expect: {}
      - desc: index -5 first (the value 1 with it would be 10 us, taken with the value)
        sdo_write: {obj: 0x60C2, sub: 2, value: -5}
        expect: {}
      - desc: the virtual profile accepts 1.57 ms (157 x 10^-5 s)
        sdo_write: {obj: 0x60C2, sub: 1, value: 157}
        sdo_read: {obj: 0x60C2, sub: 1, value: 157}
        expect: {}
      - desc: 0 is no period - 0x06090030
        sdo_write: {obj: 0x60C2, sub: 1, value: 0, abort: 0x06090030}
        expect: {}
      - desc: 0.4 ms is below min_period_s 0.5 ms - 0x06090030
        sdo_write: {obj: 0x60C2, sub: 1, value: 40, abort: 0x06090030}
        expect: {}
      - desc: back to 1 ms at index -3, value first this time (1 x 10^-3 after the index write)
        sdo_write: {obj: 0x60C2, sub: 2, value: -3}
        expect: {}
      - desc: 25 ms is above max_period_s 20 ms - 0x06090030
        sdo_write: {obj: 0x60C2, sub: 1, value: 25, abort: 0x06090030}
        expect: {}

  - name: interpolation_period_akd_profile_refuses_1_57_ms
    sets: [drive.profile=akd]
    pdo: false
    steps:
      - desc: index -5
        sdo_write: {obj: 0x60C2, sub: 2, value: -5}
        expect: {}
      - desc: 1.57 ms is not whole milliseconds - the AKD refuses it with 0x06090030
        sdo_write: {obj: 0x60C2, sub: 1, value: 157, abort: 0x06090030}
        sdo_read: {obj: 0x60C2, sub: 1, value: 1}
        expect: {}
      - desc: 2 ms written as 200 x 10^-5 s is whole milliseconds
        sdo_write: {obj: 0x60C2, sub: 1, value: 200}
        expect: {}
      - desc: index -3
        sdo_write: {obj: 0x60C2, sub: 2, value: -3}
        expect: {}
      - desc: 1 ms
        sdo_write: {obj: 0x60C2, sub: 1, value: 1}
        sdo_read: {obj: 0x60C2, sub: 1, value: 1}
        expect: {}

  - name: interpolation_period_fixed_while_enabled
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
      - desc: changing the period in operation enabled - 0x08000022
        sdo_write: {obj: 0x60C2, sub: 1, value: 2, abort: 0x08000022}
        expect: {}
