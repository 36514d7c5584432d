# The held-out verdict (issue 15, docs/results.md): the tuned laws and the ablations of tuned RJTSC,
# run on the held-out rigs of the 100-rig study (seed 2026, draw indices 0..99; the tuning used
# training seed 1, draw indices 2^30 + i: no rig in common) next to the paper-gain laws already
# in that store:
#   stewart-hil campaign --rigs 100 --seed 2026 --out runs/study-100 --variants docs/results/variants.yaml
# Paths are relative to this file; the tuned files are config/tuned/<law>.yaml (each a copy of
# docs/tuning-runs/<law>/<law>.yaml). docs/results.md has the commands that ran on which rigs:
#   --rigs 100 --controllers RJTSC-tuned,RJSC-tuned,PIDJSC-tuned             (the verdict)
#   --rigs 100 --controllers RJTSC-tuned-no-adaptation,...-no-robust         (the ablations)
#   --rigs 20 --motions roll,surge,heave --controllers RJTSC-load,...,PIDJSC-tuned-load
#                                                                            (the load change)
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
# The load change: +100 kg (rig.load_step.mass_kg) at the platform's centre of mass at 6 s of rig
# time (mid-motion on all six motions: the motion starts at about 2.3 s); the laws are not told.
RJTSC-load:
  controller: RJTSC
  set: [rig.load_step.at_s=6.0]
  note: the paper-gain RJTSC, +100 kg at 6 s
RJTSC-tuned-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  set: [rig.load_step.at_s=6.0]
  note: tuned RJTSC, +100 kg at 6 s
RJTSC-tuned-no-adaptation-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  set:
    - "control.friction.gamma1=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
    - "control.friction.gamma2=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
    - rig.load_step.at_s=6.0
  note: (a) with the load change
RJTSC-tuned-conservative-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc.yaml
  set: [control.rjtsc.estimator=conservative, rig.load_step.at_s=6.0]
  note: "(b) with the load change (the fast estimator's load-scheduled bounds against fixed ones)"
RJSC-tuned-load:
  controller: RJSC
  include: ../../config/tuned/rjsc.yaml
  set: [rig.load_step.at_s=6.0]
  note: tuned RJSC, +100 kg at 6 s
PIDJSC-tuned-load:
  controller: PIDJSC
  include: ../../config/tuned/pidjsc.yaml
  set: [rig.load_step.at_s=6.0]
  note: tuned PIDJSC, +100 kg at 6 s
# The re-tune with the load change in the search (docs/tuning.md "(e)": --load-margin 100
# --load-in-search, the same seed, rigs, motions and budget), on the same held-out rigs.
RJTSC-retuned:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  note: RJTSC re-tuned with the +100 kg load change in the search (config/tuned/rjtsc-load.yaml)
RJTSC-retuned-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set: [rig.load_step.at_s=6.0]
  note: re-tuned RJTSC, +100 kg at 6 s
# The paper-gain RJTSC after the re-tuned gains became RJTSC's defaults (25 Dec 2026): the rows
# labelled RJTSC and RJTSC-load above were made before, with these gains (config/paper/rjtsc.yaml);
# run now, RJTSC and RJTSC-load are the re-tuned defaults, which this store's check refuses
# (its configuration holds the paper gains as RJTSC's defaults).
RJTSC-paper:
  controller: RJTSC
  include: ../../config/paper/rjtsc.yaml
  note: RJTSC with the paper's gains (config/paper/rjtsc.yaml), the default until 25 Dec 2026
RJTSC-paper-load:
  controller: RJTSC
  include: ../../config/paper/rjtsc.yaml
  set: [rig.load_step.at_s=6.0]
  note: the paper-gain RJTSC, +100 kg at 6 s
# Which term of the re-tuned RJTSC (RJTSC's defaults since 25 Dec 2026) does the work: one term
# off at a time, as the ablations of the first tuned RJTSC above (on 20 of the held-out rigs).
RJTSC-retuned-no-adaptation:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set:
    - "control.friction.gamma1=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
    - "control.friction.gamma2=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
  note: (a) adaptation off (Gamma ~ 0, the shared keys, which win over RJTSC's own default)
RJTSC-retuned-conservative:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set: [control.rjtsc.estimator=conservative]
  note: (b) the conservative fixed-bound estimator in place of the fast one
RJTSC-retuned-no-nominal:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set: [control.rjtsc.nominal_dynamics=false]
  note: (c) without the nominal dynamics M0, C0, G0
RJTSC-retuned-no-robust:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set: [control.rjtsc.robust_term=false]
  note: (d) without the Lyapunov robust term u2
# The PIDJSC re-tune with the load change in the search (docs/tuning.md "(e)"; the same seed,
# rigs, motions and budget), on the same held-out rigs.
PIDJSC-retuned:
  controller: PIDJSC
  include: ../../config/tuned/pidjsc-load.yaml
  note: PIDJSC re-tuned with the +100 kg load change in the search (config/tuned/pidjsc-load.yaml)
PIDJSC-retuned-load:
  controller: PIDJSC
  include: ../../config/tuned/pidjsc-load.yaml
  set: [rig.load_step.at_s=6.0]
  note: re-tuned PIDJSC, +100 kg at 6 s
# The same four ablations of the re-tuned RJTSC with the load change (+100 kg at 6 s), on the load
# change's 20 held-out rigs x roll, surge, heave, beside RJTSC-retuned-load.
RJTSC-retuned-no-adaptation-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set:
    - "control.friction.gamma1=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
    - "control.friction.gamma2=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]"
    - rig.load_step.at_s=6.0
  note: (a) adaptation off, with the load change
RJTSC-retuned-conservative-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set: [control.rjtsc.estimator=conservative, rig.load_step.at_s=6.0]
  note: "(b) the conservative estimator, with the load change (fixed bounds against load-scheduled ones)"
RJTSC-retuned-no-nominal-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set: [control.rjtsc.nominal_dynamics=false, rig.load_step.at_s=6.0]
  note: (c) without the nominal dynamics, with the load change
RJTSC-retuned-no-robust-load:
  controller: RJTSC
  include: ../../config/tuned/rjtsc-load.yaml
  set: [control.rjtsc.robust_term=false, rig.load_step.at_s=6.0]
  note: (d) without the robust term, with the load change
