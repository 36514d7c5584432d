# Six Kollmorgen AKD-class CiA 402 drives on a real SocketCAN adapter (can0, 1 Mbit/s).
# Use: stewart-hil drives scan|check|configure --config config/hardware/akd.yaml
#      stewart-hil run --config config/hardware/akd.yaml --dry-run
# Merged over the defaults in config/*.yaml; only what differs from the virtual rig is here.
# The guide, step by step, and the source of every value: docs/hardware.md.
can:
  interface: socketcan
  channel: can0
  bitrate: 1000000             # AKD: 125/250/500/1000 kbit/s (FBUS.PARAM01); 1 Mbit/s for the budget
  node_ids: [1, 2, 3, 4, 5, 6] # leg i is driven by node_ids[i] (AKD rotary switches S1/S2 or FBUS.PARAM02)
  # Drives configured once (`drives configure --store`), every run reads back and refuses any
  # difference instead of writing (exit status 2, one line; `drives check` lists them all).
  commissioning: verify
  # Checked against 0x1000 / 0x1018 of every node (0 = not checked):
  identity:
    device_type: 0x00020192    # AKD CANopen manual, object 1000h: "a read access delivers 0x00020192"
                               # (CiA 402 servo drive); set 0 if a firmware sets its mode bits 28-31
    vendor_id: 0x0000006A      # Kollmorgen's CiA-assigned vendor id (AKD web help, object 1018h sub 1)
    product_code: 0            # not checked: the AKD's 1018h:02 encodes voltage and current class
                               # (e.g. "M006"), so it differs between drive sizes; `drives scan` shows
                               # it: set it here to pin the drive model
  # The map within the bus budget at 1 Mbit/s (design notes, section 5): SYNC 55 us + 6 x RPDO1
  # (2 B torque) 75 us + 6 x TPDO1 (4 B position) 95 us = 1075 us per cycle = 54 % of 2 ms.
  # (1 ms would be 107 %: refused, can.budget_refuse.) Event PDOs (controlword, statusword) are
  # sent on change only.
  pdo:
    rpdo:
      - {number: 1, cob_base: 0x200, transmission: 1, entries: [[0x6071, 0, 16]]}
      - {number: 2, cob_base: 0x300, transmission: 255, entries: [[0x6040, 0, 16]]}
    tpdo:
      - {number: 1, cob_base: 0x180, transmission: 1, entries: [[0x6064, 0, 32]]}
      - {number: 2, cob_base: 0x280, transmission: 255, entries: [[0x6041, 0, 16]]}

drive:
  profile: akd                 # 0x60C2 accepts whole milliseconds only (AKD rule; the emulator too)
  heartbeat_producer_ms: 100   # 0x1017 of each drive (AKD default: 0, off)
  master_heartbeat_ms: 100     # the master's heartbeat (node can.master_node_id)
  heartbeat_consumer_ms: 500   # 0x1016: the drive faults when the master is silent this long

run:
  # The AKD runs whole-millisecond cycles only; 2 ms keeps the bus at 54 % (see can.pdo).
  period_s: 0.002
  lockstep: false              # real drives never wait: the SYNC is paced by the clock

# SET FROM THE HARDWARE (docs/hardware.md, section 4). These are the units at the CAN edge:
# torque in per-mille of the rated torque, position in counts. The values below are the nominal
# AKM22E-class motor and 5 mm screw of config/cylinder.yaml: replace them with your nameplates.
cylinder:
  screw_lead_m: 0.005          # screw lead P (datasheet of the cylinder): leg force = 2 pi T / P
  motor:
    rated_torque_nm: 0.84      # the drive's 0x6076 / 1000 (mN m); `drives check` compares them
    peak_torque_nm: 2.76       # motor peak torque (or the drive's peak current limit x Kt)
  encoder_counts_per_rev: 1048576   # counts of 0x6064 per motor revolution (AKD default 2^20)
  length_at_zero_counts_m: 0.65     # leg length at 0 counts: from homing (docs/hardware.md, 7)
