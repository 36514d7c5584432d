# The held-out verdict (issue 15, docs/results.md): the tuned laws and the ablations of tuned RJTSC,
# run on the held-out rigs of the 100-rig study (seed 2026, draw indices 0..99; the tuning used
# training seed 1, draw indices 2^30 + i: no rig in common) next to the paper-gain laws already
# in that store:
#   stewart-hil campaign --rigs 100 --seed 2026 --out runs/study-100 --variants docs/results/variants.yaml
# Paths are relative to this file. The tuned files must exist first (cp docs/tuning-runs/<law>/<law>.yaml
# config/tuned/): on this commit only RJTSC has accepted gains (docs/tuning.md, "The tuning on this
# commit"), so this file is the plan of the held-out study, not yet its record.
RJTSC-tuned:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  note: RJTSC with the gains stewart-hil tune accepted (config/tuned/rjtsc.yaml)
RJSC-tuned:
  controller: RJSC
  include: ../../config/tuned/rjsc.yaml
  note: RJSC with the gains stewart-hil tune accepted (config/tuned/rjsc.yaml)
PIDJSC-tuned:
  controller: PIDJSC
  include: ../../config/tuned/pidjsc.yaml
  note: PIDJSC with the gains stewart-hil tune accepted (config/tuned/pidjsc.yaml)
# Which term of tuned RJTSC does the work: one term off at a time.
RJTSC-tuned-no-adaptation:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  set:
    - "control.friction.gamma1=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
    - "control.friction.gamma2=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
  note: (a) adaptation off (Gamma ~ 0; they must be > 0)
RJTSC-tuned-conservative:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  set: [control.rjtsc.estimator=conservative]
  note: (b) the conservative fixed-bound estimator in place of the fast one
RJTSC-tuned-no-nominal:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  set: [control.rjtsc.nominal_dynamics=false]
  note: (c) without the nominal dynamics M0, C0, G0
RJTSC-tuned-no-robust:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  set: [control.rjtsc.robust_term=false]
  note: (d) without the Lyapunov robust term u2
