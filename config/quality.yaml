# Force quality of a run: the leg forces' content above a cutoff, what a tracking result costs
# the motors (run.json "force_quality", compare.json, the campaign store). Method and sources:
# docs/study.md ("Force quality").
quality:
  highpass_hz: 30.0            # design notes 9: the limit cycles sit at 55-65 Hz, the motions below 1 Hz
  highpass_order: 4            # Butterworth order, applied forward and backward (zero phase)
  window_fraction: 0.5         # the middle half of the evaluated window (away from the ramps)
  max_window_s: 120.0          # at most this much of the window is kept for it (bounded memory)
