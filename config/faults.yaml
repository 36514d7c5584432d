# Fault injection on the CAN bus (stewart_hil.inject). Default: no faults.
# Grammar, kinds and semantics: docs/faults.md. The same faults can be given on the command line
# as one compact string (e.g. --faults "drop:rate=0.01,ids=0x181-0x186;busoff:at=1000,cycles=50").
faults:
  seed: 0                      # seeds every random choice; each fault has its own stream
  sync_id: 0x080               # the COB-ID counted as one cycle (at=N is the N-th SYNC)
  log_jsonl: ""                # append every injected fault to this JSONL file ("" = none)
  inject: null                 # the faults: null = none, or a list (compact strings or mappings)
  # inject:
  #   - "drop:rate=0.01,ids=0x181-0x186"           # 1 % of TPDO1 of nodes 1-6, both directions
  #   - {kind: drop, rate: 0.001, burst: 5, dir: rx}   # bursts of 5 consecutive received frames
  #   - {kind: delay, ms: [1, 3], rate: 0.1, ids: "0x181-0x186"}   # 10 % late by 1-3 ms
  #   - {kind: delay, syncs: 1, ids: 0x183, at: 500, cycles: 20}   # node 3's TPDO1 one cycle late
  #   - "dup:rate=0.01,ids=0x281-0x286"             # duplicated statusword TPDOs
  #   - {kind: corrupt, mode: dlc, dlc: 3, ids: 0x182, count: 1, at: 800}  # one wrong-length PDO
  #   - {kind: corrupt, mode: bit, n: 1, rate: 0.001}   # single bit flips
  #   - "busoff:at=1000,cycles=50"                  # sends raise, nothing received, 50 cycles
  #   - {kind: silent, node: 3, at: 2000}            # node 3 stops transmitting at cycle 2000
  #   - {kind: emcy, node: 2, at: 1500, code: 0x2310}  # node 2 reports over-current
  #   - {kind: kill_rig, at: 3000}                   # the campaign's hook kills the rig process
