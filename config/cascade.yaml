# The cascade baseline (tvc_core.cascade), tuned by scripts/tune_cascade.py
# --robust-runs 3 --realistic-runs 12 --steps 0.6,1.6 --budget 14:
# 15 of 15 tuning runs pass (the first runs of
# campaigns/robust-dispersion.yaml and campaigns/realistic-effects.yaml).
# Use: tvc sim --controller cascade --params config/cascade.yaml
common:
  cascade:
    position_bandwidth_rad_s: 64.0
    velocity_bandwidth_rad_s: 400.0
    velocity_integral_rad_s: 36.0
    coulomb_feedforward_nm: 0.0
    breakaway_boost_nm: 0.0
    antiwindup_rad_s: 200.0
    velocity_feedforward: 0.6
    acceleration_feedforward: 1.0
