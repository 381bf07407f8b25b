# campaigns/realistic-effects.yaml held 2 s longer, to judge hunting too: the same 400 draws
# (same seed, same distributions), the step run for 3 s, every run also judged on
# "hunting_amplitude_deg <= 0" (docs/acceptance.md#hunting). SMC only: the PID fails the step
# on nearly every one of these plants already.
#
#   tvc campaign campaigns/realistic-effects-hold.yaml
#
scenario: step
controllers: [smc]
duration_s: 3.0
spec: ['hunting_amplitude_deg <= 0']
runs: 400
seed: 3
params:
  common:
    effects:                   # config/plant-realistic.yaml (each value's source there)
      torque_constant_scale: 0.92
      current_loop_bandwidth_hz: 1000.0
      voltage_limit_v: 26.0
      winding_resistance_ohm: 0.3
      winding_inductance_h: 3.0e-4
      coulomb_friction_nm: 0.02
      static_friction_ratio: 1.5
      stribeck_rate_rad_s: 5.0
      backlash_rad: 1.75e-3
      gear_stiffness_nm_per_rad: 5000.0
      flexseal_hysteresis_nm: 3.0
      flexseal_hysteresis_stiffness_nm_per_rad: 1700.0
plant:
  common:                      # one draw for both channels (one drive type, one flexseal)
    effects:
      torque_constant_scale: {uniform: [0.8, 1.0]}         # hot magnets: up to 20 % weaker
      current_loop_bandwidth_hz: {uniform: [200.0, 2000.0]}
      voltage_limit_v: {uniform: [12.0, 48.0]}             # 12 V to 48 V bus
      coulomb_friction_nm: {uniform: [0.0, 0.06]}          # 0 to 3x the realistic 0.02 N m
      static_friction_ratio: {uniform: [1.1, 2.0]}
      backlash_rad: {uniform: [0.0, 0.01]}                 # 0 to 5.7x the realistic play
      flexseal_hysteresis_nm: {uniform: [0.0, 20.0]}
