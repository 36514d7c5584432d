# Paper section 4.3 (Fig. 7/8): heave motion, 0.04 m / 0.2 Hz. Amplitude in metres.
trajectory:
  description: "heave 0.04 m / 0.2 Hz (paper section 4.3)"
  periods: 2
  sines:
    - {dof: heave, amplitude: 0.04, frequency_hz: 0.2}
