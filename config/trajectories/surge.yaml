# Paper section 4.3 (Fig. 7/8): surge motion, 0.05 m / 0.2 Hz. Amplitude in metres.
trajectory:
  description: "surge 0.05 m / 0.2 Hz (paper section 4.3)"
  periods: 2
  sines:
    - {dof: surge, amplitude: 0.05, frequency_hz: 0.2}
