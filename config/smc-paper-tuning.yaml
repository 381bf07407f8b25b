# The sliding-mode controller as tuned on the paper's plant alone, before the real EMA's
# friction was taken into account (docs/realistic-ema.md compares the two): smaller projection
# bounds, a slower fuzzy adaptation, no dead zone.
#
#   tvc campaign campaigns/realistic-effects.yaml --params config/smc-paper-tuning.yaml
common:
  smc:
    lambda1: 3.0e7
    friction_bound_nm: 30.0
    gamma1_bound_nm: 50.0
    adaptation_deadzone_m_per_s: 0.0
    adaptation_leak_per_s: 0.0
