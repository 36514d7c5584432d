# The controller process: period, pacing and records. Sources: docs/runtime.md.
run:
  period_s: 0.00157            # paper section 4.2
  lockstep: false              # real-time pacing by default; --lockstep waits for TPDOs instead
  spin_s: 0.0002               # the longest spin before a deadline (real time)
  spin_adaptive: true          # spin only as long as this machine's wake-ups need (their measured
                               # p99 oversleep + 10 us, at most spin_s); false: spin_s always
  spin_tolerance_s: 5.0e-5     # adaptive: the SYNC lateness accepted at that p99 (the spin covers only
                               # the wake-up beyond it; 0: spin p99 + 10 us). docs/runtime.md, "Pacing"
  tpdo_wait_fraction: 0.6      # real time: wait for the TPDOs of this SYNC up to this fraction of T
  late_fraction: 0.5           # a SYNC later than this fraction of the period is "late"
  realtime:
    sched_fifo_priority: 80    # applied when permitted
    cpu_affinity: [1]          # applied when permitted
    lock_memory: true
    # PM QoS CPU latency request (/dev/cpu_dma_latency, us) held while the loop runs: idle CPUs
    # stay in states they leave within this time (0: they poll); null: no request
    cpu_latency_us: 0
    # GIL hand-over (sys.setswitchinterval): how long another thread of this process (the
    # in-process rig, the CAN log writer) may keep the control thread waiting for the GIL
    switch_interval_s: 0.0005
  move_to_start_s: 2.0         # smooth move from the measured pose to the trajectory start
  stop_ramp_s: 0.5             # smooth ramp to hold at the end or on a stop request
  out_dir: runs
  # The record streams to run.bin (and the CAN log to can.*.spool) during the run; run.csv and
  # the CAN log's text format are written at close only for runs no longer than this (longer
  # runs: `stewart-hil export RUN_DIR`). Formatting costs about 80 s (CSV) + 4 min (ASC) per hour
  # of run. docs/runtime.md, "The run directory".
  record:
    text_max_s: 120.0
    # run.mcap (the run's channels and CAN frames for Foxglove and PlotJuggler) by another
    # process: at `close` (from the loop's end, while the run shuts down; runs no longer than
    # text_max_s, longer: `stewart-hil export RUN_DIR`), `during` the run (it follows run.bin and
    # the CAN spool), or `never` (export only). auto: close (on a 2-core machine the writer during
    # the run takes a fifth of a core from a real-time run and slows a lockstep loop by half:
    # docs/monitor.md, "Where run.mcap is written").
    mcap: auto
  # The live view in Foxglove (`--monitor [HOST:]PORT`) and run.mcap's 3-D frames. docs/monitor.md.
  monitor:
    rate_hz: 50.0              # samples of the row channels per second of run time (live view)
    queue: 64                  # samples waiting to be published at most; the oldest are dropped
    client_backlog: 1024       # messages the SDK queues per viewer (it drops the oldest beyond)
