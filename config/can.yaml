# The CAN link and the PDO layout the master writes at commissioning. Sources: docs/can.md.
can:
  interface: virtual           # any python-can interface: socketcan, virtual, ...
  channel: stewart-hil         # vcan0 / can0 for socketcan
  bitrate: 1000000             # bit/s (classical CAN, 11-bit ids)
  node_ids: [1, 2, 3, 4, 5, 6] # leg i is driven by node_ids[i]
  budget_warn: 0.70            # bus time per cycle as a fraction of the period: warn above
  budget_refuse: 0.90          # refuse to start above
  log_format: asc              # CAN log of every run: asc | log (candump) | blf
  sdo_timeout_s: 0.5           # every SDO request of commissioning waits this long for its answer
  boot_timeout_s: 5.0          # boot-up / heartbeat / SDO answer of every node within this
  state_timeout_s: 1.0         # an NMT or CiA 402 state change (and 0x6061) must show within this
  master_node_id: 127          # the master's node id: it produces heartbeat 0x700 + this id
  stale_cycles: 3              # a leg whose sync TPDOs are older than this many cycles is "stale"
  burst: true                  # a cycle's RPDOs (master) and a SYNC's TPDOs (rig) leave together where the transport can (udp_loopback: one datagram; docs/runtime.md)
  log_flush_s: 0.5             # the CAN log's writer process appends its ring to the spool this often (0: 50 ms)
  # Commissioning at the start of a run: write (the PDO maps, heartbeat, 0x60C2 and mode are written
  # into every drive; the virtual rig's default) or verify (they are read back and any difference
  # refuses the start: `stewart-hil drives configure --store` once, then every run verifies; the
  # hardware profiles). docs/hardware.md.
  commissioning: write
  store_timeout_s: 5.0         # `drives configure --store`: the drive's answer to 0x1010 'save' (flash)
  # Checked at commissioning against 0x1000 and 0x1018 (0 = not checked). The defaults are the
  # emulator's (config/eds/stewart_hil_emulator.eds): device type = CiA 402 servo drive.
  identity:
    device_type: 0x00020192
    vendor_id: 0x5348494C      # "SHIL": the emulator, not a CiA-assigned vendor id
    product_code: 0x00414B44   # "AKD"
  # Default mapping at 1 Mbit/s and 1.57 ms: SYNC + 6 x RPDO(2 B) + 6 x TPDO(4 B) = 68.5 %.
  # Each entry: [index, subindex, bits]. transmission 1 = every SYNC, 255 = on change (event).
  pdo:
    rpdo:
      - {number: 1, cob_base: 0x200, transmission: 1, entries: [[0x6071, 0, 16]]}
      - {number: 2, cob_base: 0x300, transmission: 255, entries: [[0x6040, 0, 16]]}
    tpdo:
      - {number: 1, cob_base: 0x180, transmission: 1, entries: [[0x6064, 0, 32]]}
      - {number: 2, cob_base: 0x280, transmission: 255, entries: [[0x6041, 0, 16]]}
