# The population of rigs a study draws from (`stewart-hil campaign`): one distribution for every
# rig quantity the controllers do not know. Sources and reasoning: docs/study.md ("The
# uncertainty model"); the rig's keys themselves: docs/rig.md.
#
# Each entry draws the rig.* key of the same path (uncertainty.friction.spread draws
# rig.friction.spread) and holds
#   dist:  uniform | normal | loguniform | fixed
#   low, high: the support, a number or a list with one range per element of a list-valued key
#          (a number: the same range for every element; every element is drawn independently).
#          normal is truncated to [low, high], its mean in the middle and its standard deviation a
#          quarter of the width (low and high are -2 and +2 sigma). loguniform needs low > 0.
#          fixed: no draw, the rig keeps its configured rig.* value (low and high are not used).
# rig.seed (the Coulomb noise streams, the velocity noise and the joint displacements) is drawn
# for every rig as well. A draw is a function of (study seed, rig index, key) alone: changing one
# entry leaves every other key's draws as they were.
uncertainty:
  mass_kg: {dist: uniform, low: 22.5, high: 37.5}          # nominal 25 kg -10 % .. +50 % (payload)
  inertia_kgm2:                                             # nominal 0.45 0.49 0.71 x 0.9 .. 1.5
    dist: uniform
    low: [0.405, 0.441, 0.639]
    high: [0.675, 0.735, 1.065]
  com_offset_m:                                             # payload placement, m in {T}
    dist: uniform
    low: [-0.02, -0.02, -0.01]
    high: [0.02, 0.02, 0.03]
  joint_error_m: {dist: uniform, low: 0.0, high: 0.0005}    # joint mounting tolerance, m
  rotor_inertia_factor: {dist: uniform, low: 0.85, high: 1.25}
  velocity_noise_mps: {dist: loguniform, low: 0.00025, high: 0.001}
  friction:
    coulomb_offset_n: {dist: normal, low: 80.0, high: 108.0}      # 94 N +-15 % (2 sigma)
    coulomb_load_slope: {dist: uniform, low: 0.19, high: 0.22}    # the paper's bounds
    viscous_ns_per_m: {dist: normal, low: 114.2, high: 171.4}     # 142.8 N s/m +-20 % (2 sigma)
    spread: {dist: normal, low: 0.85, high: 1.15}                 # per cylinder, +-15 % (2 sigma)
    stribeck_gain: {dist: uniform, low: 0.05, high: 0.30}
    stribeck_velocity_mps: {dist: loguniform, low: 0.002, high: 0.008}
    noise_fraction: {dist: uniform, low: 0.0, high: 0.05}
    noise_time_s: {dist: loguniform, low: 0.2, high: 2.0}
