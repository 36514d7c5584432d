# The friction laws `stewart-hil identify-friction --cylinders all` identified on the default
# virtual rig (config/rig.yaml, lockstep, the default protocol of config/identify.yaml; 6 x 156
# strokes, 161 s wall). Deterministic: the same command gives the same file. Regenerate with
#   stewart-hil identify-friction --cylinders all --jobs 2 --out DIR
# and copy DIR/friction.yaml over virtual-rig-friction.yaml (DIR/summary.md: the table).
# Use:  stewart-hil compare --config config/identified/virtual-rig.yaml
# These are identified values of the emulated rig, not of a real platform: for real cylinders
# identify them on the test stand and include that file instead.
cylinder:
  friction:
    include: virtual-rig-friction.yaml
