# Population studies (`stewart-hil campaign`): the engine and the report. The population itself
# is config/uncertainty.yaml. Sources and reasoning: docs/study.md.
study:
  # The paper's error bounds (section 4.3, Figs. 7-8): RJTSC "bounded within +-0.1 deg" and
  # "below +-0.7 mm"; RJSC and PIDJSC "within +-0.3 deg" and "within +-2 mm". The report gives,
  # per law and motion, the fraction of rigs whose max |error| of the commanded DOF is within each.
  bounds:
    rjtsc: {rotation_deg: 0.1, translation_mm: 0.7}
    baselines: {rotation_deg: 0.3, translation_mm: 2.0}
  # Paired ratios: the median over the rigs with a percentile bootstrap interval.
  bootstrap:
    resamples: 2000
    confidence: 0.95
    seed: 0
  # Ray: a task whose worker process died is resubmitted this many times (Ray max_retries);
  # each run takes task_cpus of a node's CPUs; at most window_per_cpu tasks per cluster CPU are
  # in flight (the rest wait in the driver, so nodes that join later get work and Ctrl-C has
  # little to cancel).
  max_retries: 2
  task_cpus: 1.0
  window_per_cpu: 2
