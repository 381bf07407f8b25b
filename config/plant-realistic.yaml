# A realistic EMA for the paper's Table II actuator (1.5 N m motor at 20 A, Kt 0.075 N m/A,
# 6 mm lead, 3:1 gear, 9.2 kg m^2 nozzle): the effects the paper's plant leaves out, on the plant
# side only (the controllers never read the `effects` section).
#
#   tvc sim --scenario robust --plant-params config/plant-realistic.yaml
#
# Where each value comes from ("assumed" = a value typical of the class of part, not a datasheet
# of a particular one; the sweep of docs/realistic-ema.md shows how far each can move before a
# controller fails). Every parameter, its unit and range: `tvc params plant` or tvc_core/params.py.
common:
  effects:
    # Kt falls with magnet temperature: NdFeB loses about 0.12 %/K of remanence (the reversible
    # temperature coefficient of Br of high-coercivity NdFeB grades); magnets 70 K above the
    # temperature Kt was measured at give 1 - 0.0012 x 70 = 0.92. The drive still limits the
    # current to 20 A, so the torque limit is 1.38 N m.
    torque_constant_scale: 0.92
    # A digital drive with 10-20 kHz PWM closes its current loop at about 1-3 kHz; the low end
    # (assumed).
    current_loop_bandwidth_hz: 1000.0
    # The 28 V DC bus of aerospace equipment (MIL-STD-704: 22-29 V in normal operation) less
    # about 2 V of switch drop and PWM dead time.
    voltage_limit_v: 26.0
    # DC-motor-equivalent winding (assumed): 0.3 Ohm is a motor constant Kt / sqrt(R) of
    # 0.14 N m/sqrt(W), usual for a slotted servo motor of this torque; L / R = 1 ms.
    winding_resistance_ohm: 0.3
    winding_inductance_h: 3.0e-4
    # Motor bearings and seals, gear mesh and the preloaded ball screw's drag, seen at the
    # motor shaft (assumed): 1.3 % of the peak torque, breakaway 1.5 times that, falling to the
    # Coulomb level above 5 rad/s of motor (1.6 mm/s at the nut).
    coulomb_friction_nm: 0.02
    static_friction_ratio: 1.5
    stribeck_rate_rad_s: 5.0
    # A reduced-backlash precision planetary gear: 6 arcmin of play at its output and a
    # torsional stiffness of about 1.5 N m/arcmin (assumed; precision gears of this size list
    # 3-15 arcmin and 1-5 N m/arcmin). Through the 6 mm lead that is 1.7 um of play at the nut
    # and a series stiffness 3.5 % below the shaft's Kr.
    backlash_rad: 1.75e-3
    gear_stiffness_nm_per_rad: 5000.0
    # Flexseal hysteresis (Dahl model, assumed): 3 N m, of the order of the paper's own flexseal
    # torque Fn at the sine's peak rate (about 5 N m), reached within about 0.1 deg of a
    # reversal (3 N m / 1700 N m/rad = 0.1 deg).
    flexseal_hysteresis_nm: 3.0
    flexseal_hysteresis_stiffness_nm_per_rad: 1700.0
