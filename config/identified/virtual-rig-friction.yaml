# Identified friction laws, one per leg (stewart-hil identify-friction --cylinders).
# legs[i] is the cylinder on can.node_ids[i]; the top-level law is the summary across legs.
# Use it as: cylinder: {friction: {include: friction.yaml}}
coulomb_offset_n: 94.1883
coulomb_load_slope: 0.204798
viscous_ns_per_m: 142.992
bounds: {coulomb_slope_lo: 0.0, coulomb_slope_hi: 0.417894, viscous_lo_ns_per_m: 126.45, viscous_hi_ns_per_m: 159.238}
legs:
- coulomb_offset_n: 99.6088
  coulomb_load_slope: 0.217031
  viscous_ns_per_m: 154.096
  bounds: {coulomb_slope_lo: 0.197263, coulomb_slope_hi: 0.236799, viscous_lo_ns_per_m: 148.953, viscous_hi_ns_per_m: 159.238}
- coulomb_offset_n: 89.2145
  coulomb_load_slope: 0.193687
  viscous_ns_per_m: 136.328
  bounds: {coulomb_slope_lo: 0.17356, coulomb_slope_hi: 0.213814, viscous_lo_ns_per_m: 131.949, viscous_hi_ns_per_m: 140.706}
- coulomb_offset_n: 96.5822
  coulomb_load_slope: 0.210507
  viscous_ns_per_m: 147.32
  bounds: {coulomb_slope_lo: 0.190388, coulomb_slope_hi: 0.230626, viscous_lo_ns_per_m: 141.756, viscous_hi_ns_per_m: 152.885}
- coulomb_offset_n: 86.8523
  coulomb_load_slope: 0.186493
  viscous_ns_per_m: 131.761
  bounds: {coulomb_slope_lo: 0.168159, coulomb_slope_hi: 0.204827, viscous_lo_ns_per_m: 126.45, viscous_hi_ns_per_m: 137.071}
- coulomb_offset_n: 101.601
  coulomb_load_slope: 0.222116
  viscous_ns_per_m: 151.017
  bounds: {coulomb_slope_lo: 0.200254, coulomb_slope_hi: 0.243978, viscous_lo_ns_per_m: 145.707, viscous_hi_ns_per_m: 156.326}
- coulomb_offset_n: 91.2708
  coulomb_load_slope: 0.198955
  viscous_ns_per_m: 137.427
  bounds: {coulomb_slope_lo: 0.178581, coulomb_slope_hi: 0.219328, viscous_lo_ns_per_m: 132.052, viscous_hi_ns_per_m: 142.803}
fit:
  per_leg: true
  identified_legs: [0, 1, 2, 3, 4, 5]
  summary_rule: 'top-level law: mean a, b, Fv of the identified legs; slope bounds holding every identified
    leg''s own band [a_i + b_lo_i F, a_i + b_hi_i F] over its bound_loads_n; viscous bounds the envelope.
    The controllers use legs (one law per can.node_ids entry).'
  legs:
  - leg: 0
    node_id: 1
    identified: true
    model: F_f = sgn(v) (coulomb_offset_n + coulomb_load_slope F_L) + viscous_ns_per_m v
    method: weighted least squares, weight of a point = window length / Fc_hat(F_L)^2 (two passes)
    points: 144
    dof: 141
    confidence: 0.95
    stderr: {coulomb_offset_n: 0.289249, coulomb_load_slope: 0.00103287, viscous_ns_per_m: 1.52345}
    ci:
      coulomb_offset_n: [99.037, 100.181]
      coulomb_load_slope: [0.214989, 0.219073]
      viscous_ns_per_m: [151.084, 157.108]
    correlation_offset_slope: -0.689751
    residual_rms_n: 1.88797
    residual_std_n: 1.76731
    load_range_n: [98.1, 588.6]
    velocity_range_mps: [0.00992486, 0.240139]
    bounds_rule: coulomb slope b +- max over the loads F_L in bound_loads_n of (h(F_L) + |lack of fit
      at F_L|) / F_L, h = 3 sigma of a + b F_L; viscous Fv +- (3 se_Fv + |lack of fit at the fastest speed|
      / v_max)
    bound_loads_n: [42.6225, 588.6]
    lack_of_fit_n: {'98.1': -0.0600582, '196.2': 0.694416, '294.3': -0.010344, '392.4': -1.02805, '490.5': 0.286914,
      '588.6': 0.0295727}
    bound_sigma: 3.0
    slope_margin: 0.0197683
    viscous_margin_ns_per_m: 5.14241
    low_speed:
    - {speed_mps: 0.005, direction: -1, points: 5, fitted: false, excess_over_model: 0.0202801, excess_std: 0.0168534}
    - {speed_mps: 0.005, direction: 1, points: 5, fitted: false, excess_over_model: 0.0328247, excess_std: 0.0125834}
    - {speed_mps: 0.01, direction: -1, points: 17, fitted: true, excess_over_model: -0.000478747, excess_std: 0.0106895}
    - {speed_mps: 0.01, direction: 1, points: 17, fitted: true, excess_over_model: 0.000784313, excess_std: 0.0135412}
    - {speed_mps: 0.02, direction: -1, points: 6, fitted: true, excess_over_model: -0.0044285, excess_std: 0.0166393}
    - {speed_mps: 0.02, direction: 1, points: 6, fitted: true, excess_over_model: -0.000497354, excess_std: 0.00333284}
    - {speed_mps: 0.05, direction: -1, points: 6, fitted: true, excess_over_model: 0.00206224, excess_std: 0.0137049}
    - {speed_mps: 0.05, direction: 1, points: 6, fitted: true, excess_over_model: -0.00158427, excess_std: 0.00840425}
    - {speed_mps: 0.1, direction: -1, points: 6, fitted: true, excess_over_model: 0.00267749, excess_std: 0.0165711}
    - {speed_mps: 0.1, direction: 1, points: 6, fitted: true, excess_over_model: 0.0033279, excess_std: 0.0113542}
    - {speed_mps: 0.15, direction: -1, points: 6, fitted: true, excess_over_model: 0.0042188, excess_std: 0.0180756}
    - {speed_mps: 0.15, direction: 1, points: 6, fitted: true, excess_over_model: -0.00170379, excess_std: 0.0076438}
    - {speed_mps: 0.2, direction: -1, points: 6, fitted: true, excess_over_model: -0.000539283, excess_std: 0.0143184}
    - {speed_mps: 0.2, direction: 1, points: 6, fitted: true, excess_over_model: -0.00122424, excess_std: 0.0111261}
    - {speed_mps: 0.24, direction: -1, points: 25, fitted: true, excess_over_model: -0.00241237, excess_std: 0.014575}
    - {speed_mps: 0.24, direction: 1, points: 25, fitted: true, excess_over_model: 0.000616245, excess_std: 0.0120517}
    warnings: []
  - leg: 1
    node_id: 2
    identified: true
    model: F_f = sgn(v) (coulomb_offset_n + coulomb_load_slope F_L) + viscous_ns_per_m v
    method: weighted least squares, weight of a point = window length / Fc_hat(F_L)^2 (two passes)
    points: 144
    dof: 141
    confidence: 0.95
    stderr: {coulomb_offset_n: 0.276734, coulomb_load_slope: 0.000987664, viscous_ns_per_m: 1.45867}
    ci:
      coulomb_offset_n: [88.6674, 89.7615]
      coulomb_load_slope: [0.191735, 0.19564]
      viscous_ns_per_m: [133.444, 139.212]
    correlation_offset_slope: -0.689763
    residual_rms_n: 1.85382
    residual_std_n: 1.69156
    load_range_n: [98.1, 588.6]
    velocity_range_mps: [0.00989873, 0.240158]
    bounds_rule: coulomb slope b +- max over the loads F_L in bound_loads_n of (h(F_L) + |lack of fit
      at F_L|) / F_L, h = 3 sigma of a + b F_L; viscous Fv +- (3 se_Fv + |lack of fit at the fastest speed|
      / v_max)
    bound_loads_n: [42.6225, 588.6]
    lack_of_fit_n: {'98.1': -0.109159, '196.2': 0.39694, '294.3': -0.155705, '392.4': 1.08929, '490.5': -0.392995,
      '588.6': -0.485005}
    bound_sigma: 3.0
    slope_margin: 0.0201268
    viscous_margin_ns_per_m: 4.3785
    low_speed:
    - {speed_mps: 0.005, direction: -1, points: 6, fitted: false, excess_over_model: 0.0352098, excess_std: 0.00734697}
    - {speed_mps: 0.005, direction: 1, points: 6, fitted: false, excess_over_model: 0.0324471, excess_std: 0.0129059}
    - {speed_mps: 0.01, direction: -1, points: 17, fitted: true, excess_over_model: 0.00191284, excess_std: 0.0132833}
    - {speed_mps: 0.01, direction: 1, points: 17, fitted: true, excess_over_model: -0.00359341, excess_std: 0.0111865}
    - {speed_mps: 0.02, direction: -1, points: 6, fitted: true, excess_over_model: -0.00686698, excess_std: 0.0122244}
    - {speed_mps: 0.02, direction: 1, points: 6, fitted: true, excess_over_model: 0.00532383, excess_std: 0.00872543}
    - {speed_mps: 0.05, direction: -1, points: 6, fitted: true, excess_over_model: 0.00780036, excess_std: 0.0129327}
    - {speed_mps: 0.05, direction: 1, points: 6, fitted: true, excess_over_model: -0.0056529, excess_std: 0.0081464}
    - {speed_mps: 0.1, direction: -1, points: 6, fitted: true, excess_over_model: -0.00103125, excess_std: 0.00529858}
    - {speed_mps: 0.1, direction: 1, points: 6, fitted: true, excess_over_model: 0.0012792, excess_std: 0.0120245}
    - {speed_mps: 0.15, direction: -1, points: 6, fitted: true, excess_over_model: 0.00117778, excess_std: 0.0241352}
    - {speed_mps: 0.15, direction: 1, points: 6, fitted: true, excess_over_model: 0.0117403, excess_std: 0.0120631}
    - {speed_mps: 0.2, direction: -1, points: 6, fitted: true, excess_over_model: -0.0047456, excess_std: 0.0164806}
    - {speed_mps: 0.2, direction: 1, points: 6, fitted: true, excess_over_model: -0.00407161, excess_std: 0.0118943}
    - {speed_mps: 0.24, direction: -1, points: 25, fitted: true, excess_over_model: -0.00169871, excess_std: 0.0120971}
    - {speed_mps: 0.24, direction: 1, points: 25, fitted: true, excess_over_model: 0.000978861, excess_std: 0.016221}
    warnings: []
  - leg: 2
    node_id: 3
    identified: true
    model: F_f = sgn(v) (coulomb_offset_n + coulomb_load_slope F_L) + viscous_ns_per_m v
    method: weighted least squares, weight of a point = window length / Fc_hat(F_L)^2 (two passes)
    points: 144
    dof: 141
    confidence: 0.95
    stderr: {coulomb_offset_n: 0.290864, coulomb_load_slope: 0.00103909, viscous_ns_per_m: 1.53216}
    ci:
      coulomb_offset_n: [96.0071, 97.1572]
      coulomb_load_slope: [0.208453, 0.212561]
      viscous_ns_per_m: [144.291, 150.349]
    correlation_offset_slope: -0.689731
    residual_rms_n: 1.93514
    residual_std_n: 1.77746
    load_range_n: [98.1, 588.6]
    velocity_range_mps: [0.00990901, 0.240153]
    bounds_rule: coulomb slope b +- max over the loads F_L in bound_loads_n of (h(F_L) + |lack of fit
      at F_L|) / F_L, h = 3 sigma of a + b F_L; viscous Fv +- (3 se_Fv + |lack of fit at the fastest speed|
      / v_max)
    bound_loads_n: [42.6225, 588.6]
    lack_of_fit_n: {'98.1': 0.0706758, '196.2': -0.412658, '294.3': -0.441238, '392.4': -0.343908, '490.5': 0.417241,
      '588.6': 0.0573199}
    bound_sigma: 3.0
    slope_margin: 0.0201191
    viscous_margin_ns_per_m: 5.56482
    low_speed:
    - {speed_mps: 0.005, direction: -1, points: 5, fitted: false, excess_over_model: 0.0364481, excess_std: 0.0146193}
    - {speed_mps: 0.005, direction: 1, points: 5, fitted: false, excess_over_model: 0.0296964, excess_std: 0.024876}
    - {speed_mps: 0.01, direction: -1, points: 17, fitted: true, excess_over_model: -0.000425516, excess_std: 0.0104545}
    - {speed_mps: 0.01, direction: 1, points: 17, fitted: true, excess_over_model: -0.0029619, excess_std: 0.014362}
    - {speed_mps: 0.02, direction: -1, points: 6, fitted: true, excess_over_model: 0.00321327, excess_std: 0.0136719}
    - {speed_mps: 0.02, direction: 1, points: 6, fitted: true, excess_over_model: 0.00372289, excess_std: 0.0114503}
    - {speed_mps: 0.05, direction: -1, points: 6, fitted: true, excess_over_model: -0.00190149, excess_std: 0.0174021}
    - {speed_mps: 0.05, direction: 1, points: 6, fitted: true, excess_over_model: 0.00303011, excess_std: 0.0143846}
    - {speed_mps: 0.1, direction: -1, points: 6, fitted: true, excess_over_model: -0.00117459, excess_std: 0.00910719}
    - {speed_mps: 0.1, direction: 1, points: 6, fitted: true, excess_over_model: 0.000197997, excess_std: 0.00923309}
    - {speed_mps: 0.15, direction: -1, points: 6, fitted: true, excess_over_model: 0.00166705, excess_std: 0.0138505}
    - {speed_mps: 0.15, direction: 1, points: 6, fitted: true, excess_over_model: 0.00814041, excess_std: 0.00803307}
    - {speed_mps: 0.2, direction: -1, points: 6, fitted: true, excess_over_model: -0.00697761, excess_std: 0.00964599}
    - {speed_mps: 0.2, direction: 1, points: 6, fitted: true, excess_over_model: 0.00646181, excess_std: 0.00558322}
    - {speed_mps: 0.24, direction: -1, points: 25, fitted: true, excess_over_model: 0.00249589, excess_std: 0.0160968}
    - {speed_mps: 0.24, direction: 1, points: 25, fitted: true, excess_over_model: -0.00533369, excess_std: 0.0133309}
    warnings: []
  - leg: 3
    node_id: 4
    identified: true
    model: F_f = sgn(v) (coulomb_offset_n + coulomb_load_slope F_L) + viscous_ns_per_m v
    method: weighted least squares, weight of a point = window length / Fc_hat(F_L)^2 (two passes)
    points: 144
    dof: 141
    confidence: 0.95
    stderr: {coulomb_offset_n: 0.268352, coulomb_load_slope: 0.000955617, viscous_ns_per_m: 1.41449}
    ci:
      coulomb_offset_n: [86.3218, 87.3828]
      coulomb_load_slope: [0.184604, 0.188383]
      viscous_ns_per_m: [128.964, 134.557]
    correlation_offset_slope: -0.689937
    residual_rms_n: 1.91032
    residual_std_n: 1.6399
    load_range_n: [98.1, 588.6]
    velocity_range_mps: [0.0099112, 0.240122]
    bounds_rule: coulomb slope b +- max over the loads F_L in bound_loads_n of (h(F_L) + |lack of fit
      at F_L|) / F_L, h = 3 sigma of a + b F_L; viscous Fv +- (3 se_Fv + |lack of fit at the fastest speed|
      / v_max)
    bound_loads_n: [42.6225, 588.6]
    lack_of_fit_n: {'98.1': -0.0552813, '196.2': 0.231537, '294.3': -0.242677, '392.4': 0.119837, '490.5': 0.160747,
      '588.6': -0.28492}
    bound_sigma: 3.0
    slope_margin: 0.0183339
    viscous_margin_ns_per_m: 5.31022
    low_speed:
    - {speed_mps: 0.005, direction: -1, points: 6, fitted: false, excess_over_model: 0.0286365, excess_std: 0.00701624}
    - {speed_mps: 0.005, direction: 1, points: 6, fitted: false, excess_over_model: 0.0337972, excess_std: 0.0190385}
    - {speed_mps: 0.01, direction: -1, points: 17, fitted: true, excess_over_model: -0.00184125, excess_std: 0.0118866}
    - {speed_mps: 0.01, direction: 1, points: 17, fitted: true, excess_over_model: -0.00485078, excess_std: 0.0114925}
    - {speed_mps: 0.02, direction: -1, points: 6, fitted: true, excess_over_model: -0.000107839, excess_std: 0.00983803}
    - {speed_mps: 0.02, direction: 1, points: 6, fitted: true, excess_over_model: 0.00859245, excess_std: 0.00833087}
    - {speed_mps: 0.05, direction: -1, points: 6, fitted: true, excess_over_model: 0.00618984, excess_std: 0.00989359}
    - {speed_mps: 0.05, direction: 1, points: 6, fitted: true, excess_over_model: -0.00164585, excess_std: 0.0191652}
    - {speed_mps: 0.1, direction: -1, points: 6, fitted: true, excess_over_model: 0.00519967, excess_std: 0.0166174}
    - {speed_mps: 0.1, direction: 1, points: 6, fitted: true, excess_over_model: 0.0055975, excess_std: 0.00876583}
    - {speed_mps: 0.15, direction: -1, points: 6, fitted: true, excess_over_model: -0.00561622, excess_std: 0.0128726}
    - {speed_mps: 0.15, direction: 1, points: 6, fitted: true, excess_over_model: 0.00309401, excess_std: 0.0142569}
    - {speed_mps: 0.2, direction: -1, points: 6, fitted: true, excess_over_model: 0.00371377, excess_std: 0.0135248}
    - {speed_mps: 0.2, direction: 1, points: 6, fitted: true, excess_over_model: 0.00592928, excess_std: 0.0158736}
    - {speed_mps: 0.24, direction: -1, points: 25, fitted: true, excess_over_model: -0.00454438, excess_std: 0.0155887}
    - {speed_mps: 0.24, direction: 1, points: 25, fitted: true, excess_over_model: 0.000315767, excess_std: 0.0132821}
    warnings: []
  - leg: 4
    node_id: 5
    identified: true
    model: F_f = sgn(v) (coulomb_offset_n + coulomb_load_slope F_L) + viscous_ns_per_m v
    method: weighted least squares, weight of a point = window length / Fc_hat(F_L)^2 (two passes)
    points: 144
    dof: 141
    confidence: 0.95
    stderr: {coulomb_offset_n: 0.322592, coulomb_load_slope: 0.00115409, viscous_ns_per_m: 1.69906}
    ci:
      coulomb_offset_n: [100.963, 102.239]
      coulomb_load_slope: [0.219835, 0.224398]
      viscous_ns_per_m: [147.658, 154.375]
    correlation_offset_slope: -0.689684
    residual_rms_n: 2.247
    residual_std_n: 1.97146
    load_range_n: [98.1, 588.6]
    velocity_range_mps: [0.00990416, 0.24016]
    bounds_rule: coulomb slope b +- max over the loads F_L in bound_loads_n of (h(F_L) + |lack of fit
      at F_L|) / F_L, h = 3 sigma of a + b F_L; viscous Fv +- (3 se_Fv + |lack of fit at the fastest speed|
      / v_max)
    bound_loads_n: [42.6225, 588.6]
    lack_of_fit_n: {'98.1': -0.0592351, '196.2': 0.408121, '294.3': -0.236513, '392.4': -0.0278761, '490.5': -1.10795,
      '588.6': 1.69169}
    bound_sigma: 3.0
    slope_margin: 0.0218618
    viscous_margin_ns_per_m: 5.30922
    low_speed:
    - {speed_mps: 0.005, direction: -1, points: 6, fitted: false, excess_over_model: 0.0287391, excess_std: 0.0152259}
    - {speed_mps: 0.005, direction: 1, points: 6, fitted: false, excess_over_model: 0.0149556, excess_std: 0.0171867}
    - {speed_mps: 0.01, direction: -1, points: 17, fitted: true, excess_over_model: 0.000118959, excess_std: 0.00968573}
    - {speed_mps: 0.01, direction: 1, points: 17, fitted: true, excess_over_model: 0.00171355, excess_std: 0.0133679}
    - {speed_mps: 0.02, direction: -1, points: 6, fitted: true, excess_over_model: 0.0021551, excess_std: 0.0096782}
    - {speed_mps: 0.02, direction: 1, points: 6, fitted: true, excess_over_model: -0.00222232, excess_std: 0.0139903}
    - {speed_mps: 0.05, direction: -1, points: 6, fitted: true, excess_over_model: -0.00589416, excess_std: 0.0125211}
    - {speed_mps: 0.05, direction: 1, points: 6, fitted: true, excess_over_model: -0.0030485, excess_std: 0.013198}
    - {speed_mps: 0.1, direction: -1, points: 6, fitted: true, excess_over_model: 0.00194189, excess_std: 0.0197866}
    - {speed_mps: 0.1, direction: 1, points: 6, fitted: true, excess_over_model: -0.00438953, excess_std: 0.0193291}
    - {speed_mps: 0.15, direction: -1, points: 6, fitted: true, excess_over_model: 0.00246551, excess_std: 0.0109023}
    - {speed_mps: 0.15, direction: 1, points: 6, fitted: true, excess_over_model: 0.00373767, excess_std: 0.0131708}
    - {speed_mps: 0.2, direction: -1, points: 6, fitted: true, excess_over_model: 0.00151813, excess_std: 0.00963308}
    - {speed_mps: 0.2, direction: 1, points: 6, fitted: true, excess_over_model: 0.0018783, excess_std: 0.0117835}
    - {speed_mps: 0.24, direction: -1, points: 25, fitted: true, excess_over_model: -0.000264707, excess_std: 0.0167351}
    - {speed_mps: 0.24, direction: 1, points: 25, fitted: true, excess_over_model: -0.000127584, excess_std: 0.016126}
    warnings: []
  - leg: 5
    node_id: 6
    identified: true
    model: F_f = sgn(v) (coulomb_offset_n + coulomb_load_slope F_L) + viscous_ns_per_m v
    method: weighted least squares, weight of a point = window length / Fc_hat(F_L)^2 (two passes)
    points: 144
    dof: 141
    confidence: 0.95
    stderr: {coulomb_offset_n: 0.297426, coulomb_load_slope: 0.00106234, viscous_ns_per_m: 1.56693}
    ci:
      coulomb_offset_n: [90.6828, 91.8588]
      coulomb_load_slope: [0.196854, 0.201055]
      viscous_ns_per_m: [134.329, 140.525]
    correlation_offset_slope: -0.689755
    residual_rms_n: 2.06362
    residual_std_n: 1.81769
    load_range_n: [98.1, 588.6]
    velocity_range_mps: [0.00991906, 0.240138]
    bounds_rule: coulomb slope b +- max over the loads F_L in bound_loads_n of (h(F_L) + |lack of fit
      at F_L|) / F_L, h = 3 sigma of a + b F_L; viscous Fv +- (3 se_Fv + |lack of fit at the fastest speed|
      / v_max)
    bound_loads_n: [42.6225, 588.6]
    lack_of_fit_n: {'98.1': -0.0637644, '196.2': 0.280773, '294.3': -0.357634, '392.4': 1.22142, '490.5': -0.706369,
      '588.6': -0.0554685}
    bound_sigma: 3.0
    slope_margin: 0.0203737
    viscous_margin_ns_per_m: 5.37555
    low_speed:
    - {speed_mps: 0.005, direction: -1, points: 5, fitted: false, excess_over_model: 0.0290541, excess_std: 0.00648409}
    - {speed_mps: 0.005, direction: 1, points: 6, fitted: false, excess_over_model: 0.0368577, excess_std: 0.00879349}
    - {speed_mps: 0.01, direction: -1, points: 17, fitted: true, excess_over_model: -0.000615454, excess_std: 0.0116928}
    - {speed_mps: 0.01, direction: 1, points: 17, fitted: true, excess_over_model: 0.000145507, excess_std: 0.0115936}
    - {speed_mps: 0.02, direction: -1, points: 6, fitted: true, excess_over_model: -0.000455329, excess_std: 0.0167896}
    - {speed_mps: 0.02, direction: 1, points: 6, fitted: true, excess_over_model: 0.00749179, excess_std: 0.0147355}
    - {speed_mps: 0.05, direction: -1, points: 6, fitted: true, excess_over_model: -0.00736146, excess_std: 0.011684}
    - {speed_mps: 0.05, direction: 1, points: 6, fitted: true, excess_over_model: -0.00690019, excess_std: 0.0239988}
    - {speed_mps: 0.1, direction: -1, points: 6, fitted: true, excess_over_model: 0.00681643, excess_std: 0.0102038}
    - {speed_mps: 0.1, direction: 1, points: 6, fitted: true, excess_over_model: 0.0017643, excess_std: 0.0102033}
    - {speed_mps: 0.15, direction: -1, points: 6, fitted: true, excess_over_model: 0.00646604, excess_std: 0.0103146}
    - {speed_mps: 0.15, direction: 1, points: 6, fitted: true, excess_over_model: -0.00278614, excess_std: 0.0118673}
    - {speed_mps: 0.2, direction: -1, points: 6, fitted: true, excess_over_model: -0.00263083, excess_std: 0.019728}
    - {speed_mps: 0.2, direction: 1, points: 6, fitted: true, excess_over_model: -0.00639917, excess_std: 0.00791445}
    - {speed_mps: 0.24, direction: -1, points: 25, fitted: true, excess_over_model: -0.00156238, excess_std: 0.0151283}
    - {speed_mps: 0.24, direction: 1, points: 25, fitted: true, excess_over_model: 0.00280251, excess_std: 0.0154686}
    warnings: []
