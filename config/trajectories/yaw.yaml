# Paper section 4.3 (Fig. 7/8): yaw motion, 6.0 deg / 0.2 Hz. Amplitude in degrees.
trajectory:
  description: "yaw 6.0 deg / 0.2 Hz (paper section 4.3)"
  periods: 2
  sines:
    - {dof: yaw, amplitude: 6.0, frequency_hz: 0.2}
