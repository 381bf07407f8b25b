# The sliding-mode controller for an EMA with real motor friction: these are the shipped
# defaults (kept as a file so that `--params config/smc-realistic-ema.yaml` still says what it
# did); config/smc-paper-tuning.yaml gives the earlier tuning, tuned on the paper's plant alone.
#
#   tvc sim --scenario step --plant-params config/plant-realistic.yaml
#   tvc campaign campaigns/realistic-effects.yaml
#
# Why each value (docs/controller.md, departures 5-7; docs/realistic-ema.md, "The SMC on a real
# EMA"): the breakaway torque Fs at the motor appears at the nozzle as Fs / N, up to 110 N m on
# the campaign's EMAs (Fc 0.06 N m, static ratio 2), so both projection bounds are 200 N m
# (0.22 N m at the motor, 15 % of the drive's 1.5 N m); lambda1 lets the fuzzy estimate reach
# that within the step; and while the reference is held a dead zone of the adaptive laws
# (0.005 deg) with a leak keeps a motor that sticks from hunting.
common:
  smc:
    lambda1: 1.0e8
    friction_bound_nm: 200.0
    gamma1_bound_nm: 200.0
    adaptation_deadzone_m_per_s: 9.0e-4
    adaptation_leak_per_s: 5.0
