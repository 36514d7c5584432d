# The CAN link and the PDO layout the master writes at commissioning. Sources: docs/can.md.
can:
  interface: virtual           # any python-can interface: socketcan, virtual, ...
  channel: stewart-hil         # vcan0 / can0 for socketcan
  bitrate: 1000000             # bit/s (classical CAN, 11-bit ids)
  node_ids: [1, 2, 3, 4, 5, 6] # leg i is driven by node_ids[i]
  budget_warn: 0.70            # bus time per cycle as a fraction of the period: warn above
  budget_refuse: 0.90          # refuse to start above
  log_format: asc              # CAN log of every run: asc | log (candump) | blf
  sdo_timeout_s: 0.5
  boot_timeout_s: 5.0
  # Default mapping at 1 Mbit/s and 1.57 ms: SYNC + 6 x RPDO(2 B) + 6 x TPDO(4 B) = 68.5 %.
  # Each entry: [index, subindex, bits]. transmission 1 = every SYNC, 255 = on change (event).
  pdo:
    rpdo:
      - {number: 1, cob_base: 0x200, transmission: 1, entries: [[0x6071, 0, 16]]}
      - {number: 2, cob_base: 0x300, transmission: 255, entries: [[0x6040, 0, 16]]}
    tpdo:
      - {number: 1, cob_base: 0x180, transmission: 1, entries: [[0x6064, 0, 32]]}
      - {number: 2, cob_base: 0x280, transmission: 255, entries: [[0x6041, 0, 16]]}
