# Paper section 4.3 (Fig. 7/8): sway motion, 0.05 m / 0.3 Hz. Amplitude in metres.
trajectory:
  description: "sway 0.05 m / 0.3 Hz (paper section 4.3)"
  periods: 2
  sines:
    - {dof: sway, amplitude: 0.05, frequency_hz: 0.3}
