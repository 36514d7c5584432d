# Paper section 4.3 (Fig. 7/8): pitch motion, 5.0 deg / 0.4 Hz. Amplitude in degrees.
trajectory:
  description: "pitch 5.0 deg / 0.4 Hz (paper section 4.3)"
  periods: 2
  sines:
    - {dof: pitch, amplitude: 5.0, frequency_hz: 0.4}
