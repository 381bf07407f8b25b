"""``cascade``: the industrial servo baseline, written as a plug-in on the control-law interface.

What a servo drive runs on an EMA (LinuxCNC's ``pid`` with FF0-FF2 and friction compensation,
ros2 control_toolbox's ``Pid`` with back-calculation anti-windup, a drive vendor's friction
compensation): an outer position P loop on the nozzle angle that commands an inner velocity PI
loop on the motor's observer rate, with feed-forward of the reference's rate and acceleration
through the nominal model and of the Coulomb friction (with a smoothed sign and a boost at
breakaway), and the velocity integrator kept from winding up by back-calculation.

It uses only what any user's law may use -- :class:`~tvc_core.controllers.ControlLaw`, the
:class:`~tvc_core.controllers.MotorObserver`, :func:`~tvc_core.params.parameter` -- and is
installed as the entry point ``cascade`` of the ``tvc.controllers`` group (tvc_core's setup.py),
as a user's package would install theirs. docs/control-laws.md explains it and how its shipped
tuning (config/cascade.yaml) was found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import fpmath
from .controllers import ControlLaw, ControlOutput, LawContext, MotorObserver
from .model import ActuatorConstants
from .params import parameter, ParameterError
from .sensors import SensorSample

__all__ = ['CascadeController', 'CascadeGains']


@dataclass(frozen=True)
class CascadeGains:
    """Gains of the cascade, as bandwidths of its loops on the nominal motor-side inertia."""

    position_bandwidth_rad_s: float = parameter(
        40.0, 'rad/s', 'Kp of the position loop: nozzle rate commanded per unit of angle error',
        0.0, 1e4, low_open=True)
    velocity_bandwidth_rad_s: float = parameter(
        400.0, 'rad/s', 'bandwidth of the velocity loop: Kv = J_eq times this', 0.0, 1e5,
        low_open=True)
    velocity_integral_rad_s: float = parameter(
        60.0, 'rad/s', 'zero of the velocity PI: Ki = Kv times this (0 = P only)', 0.0, 1e5)
    antiwindup_rad_s: float = parameter(
        200.0, 'rad/s', 'back-calculation rate: the integral is pulled back by this times the '
        'saturated part of the command', 0.0, 1e6)
    integral_limit_nm: float = parameter(
        1.5, 'N m', 'the integral term is clamped to +- this', 0.0, 1e4)
    velocity_feedforward: float = parameter(
        1.0, '1', 'weight of the rate feed-forward (reference rate into the velocity loop, and '
        'the nominal viscous and stiffness load)', 0.0, 2.0)
    acceleration_feedforward: float = parameter(
        1.0, '1', 'weight of the acceleration feed-forward (J_eq times the reference '
        'acceleration)', 0.0, 2.0)
    coulomb_feedforward_nm: float = parameter(
        0.0, 'N m', 'Coulomb friction fed forward at the motor shaft, with the sign of the '
        'commanded motor rate', 0.0, 10.0)
    breakaway_boost_nm: float = parameter(
        0.0, 'N m', 'extra friction fed forward while the motor is still (static minus '
        'Coulomb): it fades with the measured motor rate', 0.0, 10.0)
    friction_sign_rate_rad_s: float = parameter(
        2.0, 'rad/s', 'the smoothed sign tanh(w / this) of the friction feed-forward', 0.0, 1e4,
        low_open=True)
    breakaway_rate_rad_s: float = parameter(
        5.0, 'rad/s', 'the breakaway boost fades as exp(-|w_m| / this)', 0.0, 1e4, low_open=True)
    observer_bandwidth_rad_s: float = parameter(
        600.0, 'rad/s', 'bandwidth of the motor angle/rate observer', 1.0, 1e5)
    deflection_filter_hz: float = parameter(
        0.5, 'Hz', 'cut-off of the low-pass on the nozzle transducer minus motor encoder (the '
        'nozzle angle is the motor\'s plus this offset)', 0.0, 1e3, low_open=True)

    def __post_init__(self) -> None:
        if self.velocity_integral_rad_s > 0.0 and self.antiwindup_rad_s == 0.0 \
                and self.integral_limit_nm == 0.0:
            raise ParameterError('cascade.antiwindup_rad_s = 0.0: an integral needs '
                                 'back-calculation or a clamp (cascade.integral_limit_nm > 0)')


class CascadeController(ControlLaw):
    """Position P -> velocity PI, with feed-forward and friction compensation.

    .. math::

        \\omega_{n,c} = \\dot\\theta_{ref} + K_p (\\theta_{ref} - \\hat\\theta_n),\\qquad
        \\omega_{m,c} = \\omega_{n,c} / n

        u = K_v (\\omega_{m,c} - \\hat\\omega_m) + I
            + k_a J_{eq} \\ddot\\theta_{ref} / n
            + k_v [V_m \\dot\\theta_{ref} / n + N (V_n \\dot\\theta_{ref} + B_n \\theta_{ref})]
            + \\tanh(\\omega_{m,c} / w_s) [F_c + F_b e^{-|\\hat\\omega_m| / w_b}]

        \\dot I = K_v \\omega_i (\\omega_{m,c} - \\hat\\omega_m) + \\omega_{aw} (u_{sat} - u)

    with n the nozzle angle per motor angle, N the nozzle torque seen at the motor (10), J_eq
    the rigid motor-side inertia, K_v = J_eq omega_v; the integral is also clamped.
    """

    params_section = 'cascade'
    Params = CascadeGains

    def __init__(self, context: LawContext, params: CascadeGains) -> None:
        super().__init__(context, params)
        actuator = context.config.actuator
        self.constants = d = ActuatorConstants.of(actuator)
        self.torque_limit_nm = actuator.torque_limit_nm
        self.Vm = actuator.motor_damping_nm_s_per_rad
        self.Vn = actuator.nozzle_damping_nm_s_per_rad
        self.Bn = actuator.nozzle_stiffness_nm_per_rad
        self.motor_per_nozzle = 1.0 / d.nozzle_per_motor_rad
        self.observer = MotorObserver(actuator, context.period_s, params.observer_bandwidth_rad_s,
                                      context.delay_samples)
        self.retune(params)
        self.reset()

    def retune(self, params: CascadeGains) -> None:
        """New gains, keeping the integral and the estimates."""
        self.params = g = params
        self.kv = self.constants.J_eq * g.velocity_bandwidth_rad_s
        self.ki = self.kv * g.velocity_integral_rad_s
        self.alpha_defl = 1.0 - fpmath.exp(-2.0 * math.pi * g.deflection_filter_hz *
                                           self.period_s)
        self.observer.set_bandwidth(g.observer_bandwidth_rad_s)

    def reset(self) -> None:
        self.observer.reset()
        self.integral = 0.0
        self.deflection = None
        self.load_nm = 0.0            # the load the observer's prediction takes, at the nozzle

    def resync(self) -> None:
        """Estimates from the next sample again; the integral is kept."""
        self.observer.reset()
        self.deflection = None

    def update(self, y: SensorSample, ref: tuple[float, float, float]) -> ControlOutput:
        g, d, T = self.params, self.constants, self.period_s
        ref_angle, ref_rate, ref_acc = ref
        defl = d.H * y.nozzle_angle_rad - d.Hm * y.motor_angle_rad
        if self.deflection is None:
            self.deflection = defl
        else:
            self.deflection += self.alpha_defl * (defl - self.deflection)
        th_m, w_m = self.observer.update(y.motor_angle_rad, self.load_nm)
        th_n = (d.Hm * th_m + self.deflection) / d.H
        w_n = d.nozzle_per_motor_rad * w_m
        # position P: the nozzle rate to follow; the velocity loop runs on the motor
        e = ref_angle - th_n
        w_cmd = self.motor_per_nozzle * (ref_rate + g.position_bandwidth_rad_s * e)
        e_v = w_cmd - w_m
        # feed-forward through the nominal rigid model: J_eq th_m'' + Vm th_m' + N (Vn th_n' +
        # Bn th_n) = u
        u_ff = (g.acceleration_feedforward * d.J_eq * self.motor_per_nozzle * ref_acc
                + g.velocity_feedforward * (self.Vm * self.motor_per_nozzle * ref_rate
                                            + d.N * (self.Vn * ref_rate + self.Bn * ref_angle)))
        # Coulomb friction with a smoothed sign of the commanded rate, boosted at breakaway
        friction = 0.0
        if g.coulomb_feedforward_nm > 0.0 or g.breakaway_boost_nm > 0.0:
            friction = math.tanh(w_cmd / g.friction_sign_rate_rad_s) * (
                g.coulomb_feedforward_nm
                + g.breakaway_boost_nm * math.exp(-abs(w_m) / g.breakaway_rate_rad_s))
        u_raw = self.kv * e_v + self.integral + u_ff + friction
        lim = self.torque_limit_nm
        u = lim if u_raw > lim else (-lim if u_raw < -lim else u_raw)
        # the integral, pulled back by what the drive could not apply (back-calculation)
        il = g.integral_limit_nm
        i = self.integral + T * (self.ki * e_v + g.antiwindup_rad_s * (u - u_raw))
        self.integral = il if i > il else (-il if i < -il else i)
        self.observer.command(u)
        # what the prediction should expect the nozzle and the friction to take next
        self.load_nm = self.Vn * w_n + self.Bn * th_n + friction / d.N
        nan = math.nan                # no sliding variable, no gamma1
        return ControlOutput(u, (e, d.H * e, nan, friction, nan, th_m, w_m, th_n, w_n,
                                 self.deflection, u_raw))
