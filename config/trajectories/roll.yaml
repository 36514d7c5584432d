# Paper section 4.3 (Fig. 7/8): roll motion, 7.0 deg / 0.3 Hz. Amplitude in degrees.
trajectory:
  description: "roll 7.0 deg / 0.3 Hz (paper section 4.3)"
  periods: 2
  sines:
    - {dof: roll, amplitude: 7.0, frequency_hz: 0.3}
