# The sliding-mode controller for an EMA with real motor friction: its two projection bounds
# raised from 30 N m (the fuzzy friction estimate) and 50 N m (gamma1) to 100 N m. Everything
# else is the paper's tuning.
#
#   tvc sim --scenario robust --params config/smc-realistic-ema.yaml --plant-params config/plant-realistic.yaml
#   tvc campaign campaigns/realistic-effects.yaml --params config/smc-realistic-ema.yaml
#
# Why: the estimate has to carry what the nozzle's side of the model does not have, the motor's
# friction seen through the screw and the gear. Breakaway torque Fs at the motor appears at the
# nozzle as Fs / N: 69 N m for Coulomb friction of 0.05 N m (static ratio 1.5), past the 30 N m
# bound, where the estimate then sits while the motor stays stuck. 100 N m at the nozzle is
# about 0.11 N m at the motor, 7 % of the drive's 1.5 N m. On the paper's plant the sine and
# robust runs are the same to the bit with this file as without (neither bound is reached); in
# the step the estimate touches 30 N m, and the nozzle settles in 0.138 s instead of 0.140 s.
# docs/realistic-ema.md ("The SMC tuned for a real EMA") gives the campaigns with and without it.
common:
  smc:
    friction_bound_nm: 100.0
    gamma1_bound_nm: 100.0
