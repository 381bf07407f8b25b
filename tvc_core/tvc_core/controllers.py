"""Controllers of one channel, in discrete time at a fixed period, fed only from the sensors.

* :class:`SlidingModeController` -- Theorem 1 of the paper in the reduced (rigid-shaft) form
  this project uses: sliding surface (19), control law (20)-(23) with the continuous robust
  term of Remark 3, fuzzy friction estimate (16)-(18) with the adaptive laws (24), (26) and
  projection. docs/controller.md explains every departure from the printed law and why.
* :class:`PaperLiteralController` -- eqs. (19)-(27) exactly as printed, on the full model
  terms f(th_m), f(th_m'), f(th_n). With the paper's k' > 1 it is unstable: it is here so a
  user can see it fail.
* :class:`PidController` -- the PID baseline the paper compares with.

All three take a :class:`~tvc_core.sensors.SensorSample` and the reference (angle, rate,
acceleration) at the sample time and return the motor torque to apply, saturated at the
drive's limit. The command computed at sample k is applied from sample k+1 on (one sample of
computation delay); the observers account for it.

Every law, these and a user's, keeps the interface of :class:`ControlLaw` and is built by
:func:`make_controller` from its name (:func:`resolve`): a built-in kind of
:data:`CONTROLLER_KINDS`, a law installed in the entry-point group ``tvc.controllers``, or a
``module:Class`` spelling (:mod:`tvc_core.plugins`). docs/control-laws.md shows how to write one.
"""

from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

from . import fpmath, plugins
from .fuzzy import FuzzyFriction
from .model import ActuatorConstants
from .params import ActuatorParams, ChannelConfig, from_mapping, ParameterError, PidGains, \
    SmcGains
from .plugins import LawError
from .sensors import SensorSample

__all__ = ['ControlLaw', 'LawContext', 'LawError', 'resolve', 'available_laws', 'check_hil_name',
           'check_name', 'BUILTIN_LAWS', 'ControlOutput', 'MotorObserver',
           'SlidingModeController', 'PaperGains',
           'PaperLiteralController', 'PidController', 'INTERNAL_NAMES', 'CONTROLLER_KINDS',
           'HIL_CONTROLLER_KINDS', 'make_controller', 'gains_of', 'ObserverConstants',
           'SmcConstants', 'PidConstants']

# What --controller / the node's ``controller`` parameter may name. The literal law diverges
# (docs/controller.md): it runs offline to be watched failing, never against an actuator.
CONTROLLER_KINDS = ('smc', 'smc-sign', 'pid', 'smc-literal')
HIL_CONTROLLER_KINDS = ('smc', 'smc-sign', 'pid')

# Names of the internals every controller reports, in this order (the ROS suite publishes them
# under these names; unused ones are NaN).
INTERNAL_NAMES = (
    'error_rad',                 # reference minus estimated nozzle angle
    'error_m',                   # e of eq. (2), linear
    'sliding_variable_m_s',      # s of eq. (19)
    'friction_estimate_nm',      # F_hat_n, eq. (17)
    'gamma1_nm',                 # gamma1_hat, eq. (26)
    'motor_angle_est_rad',
    'motor_rate_est_rad_s',
    'nozzle_angle_est_rad',
    'nozzle_rate_est_rad_s',
    'deflection_est_m',          # low-pass of H th_n(meas) - Hm th_m(meas)
    'torque_unsaturated_nm',
)


class ControlOutput(NamedTuple):
    """What a controller returns at one sample: the torque and its internals."""

    torque_nm: float
    internals: tuple           # values in the order of INTERNAL_NAMES

    def as_dict(self) -> dict:
        return dict(zip(INTERNAL_NAMES, self.internals))


@dataclass(frozen=True)
class LawContext:
    """What a law is built from (:meth:`ControlLaw.build`): fixed for the law's life.

    Parameters
    ----------
    name : str
        The name the law was asked by (``'cascade'``, ``'my_pkg.laws:MyLaw'``).
    config : ChannelConfig
        The channel's nominal parameters: the law's model of the plant (``actuator``), the
        sensors' rate, and every section of the file, its own included (``config.laws``).
        The true plant may differ (``--plant-params``, a campaign's draws); the law never
        sees it.
    period_s : float
        The control period T [s]: :meth:`ControlLaw.update` is called once per period, at
        every sensor sample.
    delay_samples : int
        Samples between a command's computation and its application (1: the command computed
        at sample k acts from sample k+1 on).
    literal_gains : PaperGains or None
        The scenario's gains of ``smc-literal`` (only that law reads them).
    """

    name: str
    config: ChannelConfig
    period_s: float
    delay_samples: int = 1
    literal_gains: Any = None


class ControlLaw:
    """The interface every control law of one channel keeps, built-in or a user's.

    A law is a class; the suite builds one per channel with :meth:`build` and then, at every
    sample, calls :meth:`update` with the sensor sample and the reference at its time. Around
    it the suite does what no law may change or bypass (docs/control-laws.md): the reference
    guard, the sensor supervisor, arming (the law runs only while the channel is armed; it is
    :meth:`reset` at every arm), the torque limit (a torque beyond the drive's limit is
    clamped to it), and the fault guard (a law that raises, or returns a non-finite torque or
    internals of the wrong length, puts the channel in FAULT: zero torque, reported with the
    law's name and the sample). The drive's own rules (watchdog, command age, its limit) hold
    after that, in the plant node or the real drive.

    Class attributes
    ----------------
    params_section : str or None
        The name of the law's section in a parameter file (``cascade:`` beside ``smc:``).
    Params : type or None
        A frozen dataclass whose fields are declared with :func:`tvc_core.params.parameter`
        (unit, range, description): the file's section is validated against it as every other
        section is, with the same one-line refusals; the controller node declares each field
        as a read-only ROS parameter ``<channel>.<section>.<field>``. Rules spanning several
        fields go in its ``__post_init__``, raising :class:`~tvc_core.params.ParameterError`.
    """

    params_section: ClassVar[str | None] = None
    Params: ClassVar[type | None] = None

    def __init__(self, context: LawContext, params: Any) -> None:
        self.context = context
        self.params = params
        self.period_s = context.period_s

    @classmethod
    def parameters(cls, context: LawContext) -> Any:
        """The law's parameters in ``context.config`` (its section, or the defaults)."""
        if cls.Params is None:
            return None
        return context.config.laws.get(cls.params_section) or cls.Params()

    @classmethod
    def build(cls, context: LawContext, params: Any) -> 'ControlLaw':
        """A law for one channel, in its initial state."""
        return cls(context, params)

    def update(self, y: SensorSample, ref: tuple[float, float, float]) -> ControlOutput:
        """The torque for sample ``y`` and the reference at its time.

        Parameters
        ----------
        y : SensorSample
            The sample: ``stamp_s``, ``motor_angle_rad`` (encoder), ``nozzle_angle_rad``
            (transducer); ``motor_rate_rad_s``/``nozzle_rate_rad_s`` are NaN unless the
            sensors are ideal.
        ref : tuple of float
            The reference angle [rad], rate [rad/s] and acceleration [rad/s^2] at ``y``'s
            time, as the guard passed them.

        Returns
        -------
        ControlOutput
            The motor torque [N m] to apply from the next sample on, and the internals in the
            order of :data:`INTERNAL_NAMES` (NaN where the law has no such quantity): they go
            to ``/tvc/controller/state`` and the bag.
        """
        raise NotImplementedError

    def reset(self) -> None:
        """Back to the initial state (at every arm)."""

    def resync(self) -> None:
        """The samples stopped and came back (a dropout): start the estimates again from the
        next sample; what the law has learnt may be kept. By default, :meth:`reset`."""
        self.reset()

    @property
    def adaptive_parameters(self) -> list[float]:
        """Adaptive parameters to record at every sample (a fixed number; none by default)."""
        return []


# What each law's update() reads besides its state, for the compiled mirror of the laws
# (tvc_campaign.kernel), which takes them from the kernel_constants() of each class.

class ObserverConstants(NamedTuple):
    """Of :meth:`MotorObserver.update`."""

    T: float                # sample period [s]
    J_eq: float
    N: float                # (10)
    Vm: float               # (9)
    angle_gain: float
    rate_gain: float
    observer_delay: int     # commands held: the one applied is the oldest


class SmcConstants(NamedTuple):
    """Of :meth:`SlidingModeController.update` (with its observer's and fuzzy system's)."""

    H: float
    Hm: float
    N: float
    Vm: float
    torque_limit_nm: float
    alpha_defl: float       # the deflection filter's step
    k: float
    k_prime: float
    eta: float
    mass: float             # J_eq / Hm
    sign_switching: bool
    switching_gain_nm: float
    band: float             # the adaptation band [m/s]
    deadzone: float         # the adaptation's dead zone [m/s], on a held reference
    leak_factor: float      # 1 - T leak: what rho and gamma1 keep per sample within it
    gamma1_bound_nm: float
    rho_step: float         # T lambda1 b                                                  (24)
    gamma1_step: float      # T lambda3 b                                                  (26)


class PidConstants(NamedTuple):
    """Of :meth:`PidController.update` (with its observer's)."""

    H: float
    Hm: float
    T: float
    torque_limit_nm: float
    alpha_defl: float
    kp: float
    ki: float
    kd: float
    setpoint_weight: float
    integral_limit_nm: float
    integral_band_rad: float
    nozzle_per_motor_rad: float


class MotorObserver:
    """Motor angle and rate from the quantised encoder, on the rigid-actuator model.

    Predict with J_eq th_m'' = u - V_m th_m' - N L (L: the estimated nozzle load), correct with
    the encoder; the gains put both error poles at exp(-bandwidth T) (critically damped).

    Parameters
    ----------
    params : ActuatorParams
        The nominal actuator (J_eq, N, Vm come from it).
    period_s : float
        Sample period T [s].
    bandwidth_rad_s : float
        Where the two error poles sit, as a continuous-time rate [rad/s].
    delay_samples : int
        Samples between a command and its application: the prediction uses the command that
        acts over the interval just past.
    """

    def __init__(self, params: ActuatorParams, period_s: float, bandwidth_rad_s: float,
                 delay_samples: int = 1) -> None:
        constants = ActuatorConstants.of(params)
        self.period_s = period_s
        self.J_eq = constants.J_eq
        self.N = constants.N                            # (10)
        self.Vm = params.motor_damping_nm_s_per_rad     # (9)
        self.set_bandwidth(bandwidth_rad_s)
        self.delay_samples = delay_samples
        self.reset()

    def set_bandwidth(self, bandwidth_rad_s: float) -> None:
        pole = fpmath.exp(-bandwidth_rad_s * self.period_s)
        self.angle_gain = 1.0 - pole * pole
        self.rate_gain = (1.0 - pole) * (1.0 - pole) / self.period_s

    def reset(self) -> None:
        self.angle = 0.0
        self.rate = 0.0
        self.started = False
        self.pending = [0.0] * (self.delay_samples + 1)   # commands not yet applied, oldest first

    def update(self, measured_angle_rad: float, load_nm: float) -> tuple[float, float]:
        """One predict-correct step.

        Parameters
        ----------
        measured_angle_rad : float
            The encoder's motor angle at this sample [rad].
        load_nm : float
            The nozzle load the controller estimates, L in the prediction [N m].

        Returns
        -------
        angle_rad, rate_rad_s : float
            The estimated motor angle and rate.
        """
        if not self.started:
            self.angle, self.rate, self.started = measured_angle_rad, 0.0, True
            return self.angle, self.rate
        T = self.period_s
        applied = self.pending[0]         # torque applied over the last interval
        acc = (applied - self.Vm * self.rate - self.N * load_nm) / self.J_eq
        angle = self.angle + T * (self.rate + 0.5 * T * acc)
        rate = self.rate + T * acc
        innovation = measured_angle_rad - angle
        self.angle = angle + self.angle_gain * innovation
        self.rate = rate + self.rate_gain * innovation
        return self.angle, self.rate

    def command(self, torque_nm: float) -> None:
        """Record the command just sent (it acts after the delay)."""
        pend = self.pending
        del pend[0]
        pend.append(torque_nm)

    def kernel_constants(self) -> ObserverConstants:
        return ObserverConstants(T=self.period_s, J_eq=self.J_eq, N=self.N, Vm=self.Vm,
                                 angle_gain=self.angle_gain, rate_gain=self.rate_gain,
                                 observer_delay=len(self.pending))


class SlidingModeController(ControlLaw):
    """Adaptive fuzzy sliding-mode controller, reduced (rigid-shaft) form.

    With the shaft treated as rigid on the controller's time scale (its mode is at 315 Hz, the
    loop's bandwidth below 20 Hz), the motor obeys
    J_eq th_m'' = u - V_m th_m' - N (F_n + w) with J_eq = J_m + N J_n H_m / H, and

    .. math::

        e = x_{ref} - x_m - k' \\hat d,\\qquad s = \\dot e + k e                      (2, 19)

        u_e = \\frac{J_{eq}}{H_m}\\dot f_1 + V_m \\dot\\theta_m + N \\hat F_n            (21)

        u_r = \\frac{J_{eq}}{H_m}\\eta s + N \\hat\\gamma_1                            (22, 23)

        \\dot\\rho = \\lambda_1 b \\xi s,\\quad \\dot{\\hat\\gamma}_1 = \\lambda_3 b s,
        \\quad b = N H_m / J_{eq}                                                    (24, 26)

    where d_hat is the low-passed difference between the nozzle transducer and the motor
    encoder (shaft deflection and any offset) and f1' = x_ref'' + k e'.

    Parameters
    ----------
    actuator : ActuatorParams
        The nominal actuator the law is built on (J_eq, N, Hm, H, Vm, the torque limit).
    gains : SmcGains
        k, k', eta, the adaptation gains and bounds, the fuzzy partition, the observer.
    period_s : float
        Sample period [s]; the adaptive laws are integrated with forward Euler over it.
    delay_samples : int
        Computation delay the observer models.
    """

    def __init__(self, actuator: ActuatorParams, gains: SmcGains, period_s: float,
                 delay_samples: int = 1) -> None:
        self.actuator = actuator
        self.gains = gains
        d = ActuatorConstants.of(actuator)
        self.constants = d
        self.period_s = period_s
        self.mass = d.J_eq / d.Hm            # J_eq / Hm: torque per linear acceleration
        self.b = d.N * d.Hm / d.J_eq         # eq. (24)/(26) coefficient of F_n in s'
        self.torque_limit_nm = actuator.torque_limit_nm
        self.fuzzy = FuzzyFriction(gains.fuzzy_sets, gains.fuzzy_angle_range_rad,
                                   gains.fuzzy_rate_range_rad_s, gains.friction_bound_nm)
        self.observer = MotorObserver(actuator, period_s, gains.observer_bandwidth_rad_s,
                                      delay_samples)
        self.Vm = actuator.motor_damping_nm_s_per_rad
        self.retune(gains)
        self.reset()

    params_section = 'smc'
    Params = SmcGains

    @classmethod
    def parameters(cls, context: LawContext) -> SmcGains:
        return gains_of(context.name, context.config)

    @classmethod
    def build(cls, context: LawContext, params: SmcGains) -> 'SlidingModeController':
        return cls(context.config.actuator, params, context.period_s, context.delay_samples)

    def retune(self, gains: SmcGains) -> None:
        """New gains, keeping the state (estimates, adaptive parameters); the fuzzy partition
        (sets and ranges) stays as built."""
        self.gains = gains
        T = self.period_s
        self.alpha_defl = 1.0 - fpmath.exp(-2.0 * math.pi * gains.deflection_filter_hz * T)
        self.sign_switching = gains.switching == 'sign'
        self.rho_step = T * gains.lambda1 * self.b     # T lambda1 b: Euler step of (24)
        self.gamma1_step = T * gains.lambda3 * self.b     # T lambda3 b: Euler step of (26)
        self.leak_factor = 1.0 - T * gains.adaptation_leak_per_s
        self.fuzzy.bound = gains.friction_bound_nm
        self.observer.set_bandwidth(gains.observer_bandwidth_rad_s)

    def reset(self) -> None:
        self.fuzzy.reset()
        self.observer.reset()
        self.gamma1 = 0.0
        self.deflection = None
        self.friction = 0.0
        self.last_torque = 0.0

    def resync(self) -> None:
        """Start the estimates again from the next sample (after a dropout); keep what the
        adaptive laws have learnt."""
        self.observer.reset()
        self.deflection = None

    def update(self, y: SensorSample, ref: tuple[float, float, float]) -> ControlOutput:
        """The motor torque for sample ``y`` and the reference (angle [rad], rate [rad/s],
        acceleration [rad/s^2]) at its time; the internals in :data:`INTERNAL_NAMES` order.
        The torque is saturated at the drive's limit; the unsaturated one is an internal."""
        g, d = self.gains, self.constants
        H, Hm, N = d.H, d.Hm, d.N
        k, k_prime, mass = g.k, g.k_prime, self.mass
        ref_angle, ref_rate, ref_acc = ref
        # estimated states: deflection filter, then the observer with the last load estimate
        defl = H * y.nozzle_angle_rad - Hm * y.motor_angle_rad
        if self.deflection is None:
            self.deflection = defl
        else:
            self.deflection += self.alpha_defl * (defl - self.deflection)
        deflection = self.deflection
        load = self.friction if self.sign_switching else self.friction + self.gamma1
        th_m, w_m = self.observer.update(y.motor_angle_rad, load)
        x_m, v_m = Hm * th_m, Hm * w_m
        th_n, w_n = (x_m + deflection) / H, v_m / H
        # error and sliding surface                                                (2, 3, 19)
        e = H * ref_angle - x_m - k_prime * deflection
        e_dot = H * ref_rate - v_m
        s = e_dot + k * e
        # fuzzy friction estimate                                                  (16)-(18)
        self.friction = f_hat = self.fuzzy.evaluate(th_n, w_n)
        # control law: u_e (21) + u_r (22, 23)                                     (20)
        u_e = mass * (H * ref_acc + k * e_dot) + self.Vm * w_m + N * f_hat
        if self.sign_switching:
            robust = g.switching_gain_nm if s > 0.0 else (-g.switching_gain_nm if s < 0.0
                                                          else 0.0)
        else:
            robust = self.gamma1
        u_raw = u_e + mass * g.eta * s + N * robust
        lim = self.torque_limit_nm
        u = lim if u_raw > lim else (-lim if u_raw < -lim else u_raw)
        # adaptive laws, on s clipped to the adaptation band; frozen while the drive saturates
        # in the direction the adaptation pushes                                   (24), (26)
        band = g.adaptation_band_m_per_s
        s_a = s
        dz = g.adaptation_deadzone_m_per_s
        if dz > 0.0 and ref_rate == 0.0 and ref_acc == 0.0:
            # a held reference: the dead zone (no hunting on a motor that sticks)
            s_a = s - dz if s > dz else (s + dz if s < -dz else 0.0)
            if s_a == 0.0:
                self.fuzzy.leak(self.leak_factor)
                self.gamma1 *= self.leak_factor
        s_a = band if s_a > band else (-band if s_a < -band else s_a)
        if not ((u_raw > lim and s_a > 0.0) or (u_raw < -lim and s_a < 0.0)):
            self.fuzzy.adapt(self.rho_step * s_a)
            if not self.sign_switching:
                gb = g.gamma1_bound_nm
                g1 = self.gamma1 + self.gamma1_step * s_a
                self.gamma1 = gb if g1 > gb else (-gb if g1 < -gb else g1)
        self.observer.command(u)
        self.last_torque = u
        return ControlOutput(u, (ref_angle - th_n, e, s, f_hat, self.gamma1, th_m, w_m, th_n,
                                 w_n, deflection, u_raw))

    @property
    def adaptive_parameters(self) -> list[float]:
        return self.fuzzy.parameters

    def kernel_constants(self) -> SmcConstants:
        """The constants :meth:`update` reads (its observer and fuzzy system hand theirs)."""
        g, d = self.gains, self.constants
        return SmcConstants(
            H=d.H, Hm=d.Hm, N=d.N, Vm=self.Vm, torque_limit_nm=self.torque_limit_nm,
            alpha_defl=self.alpha_defl, k=g.k, k_prime=g.k_prime, eta=g.eta, mass=self.mass,
            sign_switching=self.sign_switching, switching_gain_nm=g.switching_gain_nm,
            band=g.adaptation_band_m_per_s, deadzone=g.adaptation_deadzone_m_per_s,
            leak_factor=self.leak_factor,
            gamma1_bound_nm=g.gamma1_bound_nm,
            rho_step=self.rho_step, gamma1_step=self.gamma1_step)


@dataclass(frozen=True)
class PaperGains:
    """Gains of the law as printed (paper Sec. IV); k' may be > 1 here."""

    k: float
    k_prime: float
    eta: float
    lambda1: float
    lambda2: float
    lambda3: float
    lambda4: float
    fuzzy_sets: int = 5
    fuzzy_angle_range_rad: float = math.radians(6.0)
    fuzzy_rate_range_rad_s: float = math.radians(6.0)
    friction_bound_nm: float = 30.0

    @classmethod
    def step(cls) -> 'PaperGains':
        return cls(k=15.0, k_prime=1.98, eta=200.0, lambda1=2500.0, lambda2=0.0,
                   lambda3=50000.0, lambda4=0.0)

    @classmethod
    def continuous(cls) -> 'PaperGains':
        return cls(k=10.0, k_prime=1.1, eta=40.0, lambda1=3.0e5, lambda2=0.0,
                   lambda3=1.0e4, lambda4=0.0)


class PaperLiteralController(ControlLaw):
    """Eqs. (19)-(27) exactly as printed, on the measured (or, with ideal sensors, true) states.

    Rates come from the sensors when they report them (ideal sensors), else from backward
    differences. No saturation is applied here beyond the drive's own limit.

    Parameters
    ----------
    actuator : ActuatorParams
        The full model's parameters (the law uses Jm, Jn, Kr, H, Hm, N, Vm).
    gains : PaperGains
        k, k', eta, lambda1-4 and the fuzzy partition, as printed.
    period_s : float
        Sample period [s].
    """

    def __init__(self, actuator: ActuatorParams, gains: PaperGains, period_s: float) -> None:
        p, d = actuator, ActuatorConstants.of(actuator)
        self.actuator, self.constants, self.gains, self.period_s = p, d, gains, period_s
        Jm, Jn, Kr, H, Hm, N = (p.motor_inertia_kg_m2, p.nozzle_inertia_kg_m2,
                                p.shaft_stiffness_n_per_m, d.H, d.Hm, d.N)
        kp = gains.k_prime
        a1, a2, a3 = 1.0 / Jm, H * Hm * Kr * N / Jm, H * H * Kr * N / Jm
        a4, a5, a6 = p.motor_damping_nm_s_per_rad / Jm, H * Hm * Kr / Jn, Kr * H * H / Jn
        self.c_thm = a2 * (1.0 - kp) * Hm - kp * H * a5         # f(th_m) / th_m
        self.c_wm = (1.0 - kp) * Hm * a4                         # f(th_m') / th_m'
        self.c_thn = (kp - 1.0) * Hm * a3 + kp * H * a6          # f(th_n) / th_n
        self.f2 = (1.0 - kp) * Hm * N / Jm - kp * H / Jn
        self.kHJ = kp * H / Jn
        den = (1.0 - kp) * Hm * a1
        self.inv_den = 1.0 / den if den != 0.0 else math.inf     # [(1 - k') Hm a1]^-1 (21)
        self.torque_limit_nm = p.torque_limit_nm
        self.fuzzy = FuzzyFriction(gains.fuzzy_sets, gains.fuzzy_angle_range_rad,
                                   gains.fuzzy_rate_range_rad_s, gains.friction_bound_nm)
        self.reset()

    @classmethod
    def parameters(cls, context: LawContext) -> 'PaperGains':
        return context.literal_gains or PaperGains.continuous()

    @classmethod
    def build(cls, context: LawContext, params: 'PaperGains') -> 'PaperLiteralController':
        return cls(context.config.actuator, params, context.period_s)

    def reset(self) -> None:
        self.fuzzy.reset()
        self.Lambda = self.gamma1 = self.gamma2 = 0.0
        self.prev = None
        self.last_torque = 0.0

    def resync(self) -> None:
        self.prev = None

    def update(self, y: SensorSample, ref: tuple[float, float, float]) -> ControlOutput:
        gn, d = self.gains, self.constants
        H, Hm, T = d.H, d.Hm, self.period_s
        th_m, th_n = y.motor_angle_rad, y.nozzle_angle_rad
        if math.isfinite(y.motor_rate_rad_s) and math.isfinite(y.nozzle_rate_rad_s):
            w_m, w_n = y.motor_rate_rad_s, y.nozzle_rate_rad_s
        elif self.prev is None:
            w_m = w_n = 0.0
        else:
            w_m, w_n = (th_m - self.prev[0]) / T, (th_n - self.prev[1]) / T
        self.prev = (th_m, th_n)
        ref_angle, ref_rate, ref_acc = ref
        kp = gn.k_prime
        x_ref, v_ref, a_ref = H * ref_angle, H * ref_rate, H * ref_acc
        e = x_ref - (1.0 - kp) * Hm * th_m - kp * H * th_n                   # (2), (3)
        e_dot = v_ref - (1.0 - kp) * Hm * w_m - kp * H * w_n
        s = e_dot + gn.k * e                                                  # (19)
        f_hat = self.fuzzy.evaluate(th_n, w_n)                                # (17)
        f1_dot = a_ref + gn.k * e_dot
        u_e = self.inv_den * (self.c_thm * th_m + self.c_wm * w_m + self.c_thn * th_n + f1_dot
                              + self.f2 * self.Lambda + self.kHJ * f_hat)     # (21)
        u_r = self.inv_den * (gn.eta * s + self.kHJ * self.gamma1
                              + self.f2 * self.gamma2)                        # (22, 23)
        u_raw = u_e + u_r                                                     # (20)
        lim = self.torque_limit_nm
        if not math.isfinite(u_raw):      # copysign would turn a NaN into a full-limit command
            u = 0.0
        else:
            u = u_raw if abs(u_raw) <= lim else math.copysign(lim, u_raw)
        self.fuzzy.adapt(T * gn.lambda1 * self.kHJ * s)                       # (24)
        self.Lambda += T * gn.lambda2 * self.f2 * s                           # (25)
        self.gamma1 += T * gn.lambda3 * self.kHJ * s                          # (26)
        self.gamma2 += T * gn.lambda4 * self.f2 * s                           # (27)
        self.last_torque = u
        return ControlOutput(u, (ref_angle - th_n, e, s, f_hat, self.gamma1, th_m, w_m, th_n,
                                 w_n, Hm * th_m - H * th_n, u_raw))

    @property
    def adaptive_parameters(self) -> list[float]:
        return self.fuzzy.parameters


class PidController(ControlLaw):
    """PID on the nozzle angle, the paper's baseline, with the same observer and filter.

    u = Kp (b th_ref - th_n) + Ki int(e) + Kd e',  e = th_ref - th_n(est), with the setpoint
    weight b of a 2-DOF PID; the integral term is clamped (anti-windup), stops integrating
    while the drive saturates, and with ``integral_band_rad`` integrates only near the reference
    (integral separation, the usual cure for the overshoot an integral causes on steps).

    Parameters
    ----------
    actuator : ActuatorParams
        The nominal actuator (for the observer and the torque limit).
    gains : PidGains
        Kp, Ki, Kd, the setpoint weight, the anti-windup clamp and the integral band.
    period_s : float
        Sample period [s].
    observer_bandwidth_rad_s, deflection_filter_hz : float
        Of the same observer and deflection filter the SMC uses.
    delay_samples : int
        Computation delay the observer models.
    """

    def __init__(self, actuator: ActuatorParams, gains: PidGains, period_s: float,
                 observer_bandwidth_rad_s: float = 600.0, deflection_filter_hz: float = 0.5,
                 delay_samples: int = 1) -> None:
        self.actuator, self.gains, self.period_s = actuator, gains, period_s
        self.constants = ActuatorConstants.of(actuator)
        self.torque_limit_nm = actuator.torque_limit_nm
        self.observer = MotorObserver(actuator, period_s, observer_bandwidth_rad_s,
                                      delay_samples)
        self.alpha_defl = 1.0 - fpmath.exp(-2.0 * math.pi * deflection_filter_hz * period_s)
        self.reset()

    params_section = 'pid'
    Params = PidGains

    @classmethod
    def parameters(cls, context: LawContext) -> PidGains:
        return context.config.pid

    @classmethod
    def build(cls, context: LawContext, params: PidGains) -> 'PidController':
        smc = context.config.smc          # the same observer and filter as the SMC's
        return cls(context.config.actuator, params, context.period_s,
                   smc.observer_bandwidth_rad_s, smc.deflection_filter_hz,
                   context.delay_samples)

    def retune(self, gains: PidGains) -> None:
        """New gains, keeping the integral and the estimates."""
        self.gains = gains

    def reset(self) -> None:
        self.observer.reset()
        self.integral = 0.0
        self.deflection = None
        self.last_torque = 0.0

    def resync(self) -> None:
        """Estimates from the next sample again; the integral is kept."""
        self.observer.reset()
        self.deflection = None

    def update(self, y: SensorSample, ref: tuple[float, float, float]) -> ControlOutput:
        d, gn = self.constants, self.gains
        defl = d.H * y.nozzle_angle_rad - d.Hm * y.motor_angle_rad
        if self.deflection is None:
            self.deflection = defl
        else:
            self.deflection += self.alpha_defl * (defl - self.deflection)
        th_m, w_m = self.observer.update(y.motor_angle_rad, 0.0)
        th_n = (d.Hm * th_m + self.deflection) / d.H
        w_n = d.nozzle_per_motor_rad * w_m
        e = ref[0] - th_n
        e_dot = ref[1] - w_n
        u_raw = gn.kp_nm_per_rad * (gn.setpoint_weight * ref[0] - th_n) \
            + gn.kd_nm_s_per_rad * e_dot + self.integral
        lim = self.torque_limit_nm
        u = lim if u_raw > lim else (-lim if u_raw < -lim else u_raw)
        band = gn.integral_band_rad
        if (band == 0.0 or -band < e < band) and (u == u_raw or (u_raw > lim) != (e > 0.0)):
            il = gn.integral_limit_nm
            i = self.integral + self.period_s * gn.ki_nm_per_rad_s * e
            self.integral = il if i > il else (-il if i < -il else i)
        self.observer.command(u)
        self.last_torque = u
        nan = math.nan
        return ControlOutput(u, (e, d.H * e, nan, nan, nan, th_m, w_m, th_n, w_n,
                                 self.deflection, u_raw))

    @property
    def adaptive_parameters(self) -> list[float]:
        return []

    def kernel_constants(self) -> PidConstants:
        """The constants :meth:`update` reads (its observer hands its own)."""
        d, g = self.constants, self.gains
        return PidConstants(
            H=d.H, Hm=d.Hm, T=self.period_s, torque_limit_nm=self.torque_limit_nm,
            alpha_defl=self.alpha_defl, kp=g.kp_nm_per_rad, ki=g.ki_nm_per_rad_s,
            kd=g.kd_nm_s_per_rad, setpoint_weight=g.setpoint_weight,
            integral_limit_nm=g.integral_limit_nm, integral_band_rad=g.integral_band_rad,
            nozzle_per_motor_rad=d.nozzle_per_motor_rad)


def gains_of(kind: str, cfg: ChannelConfig) -> SmcGains | PidGains:
    """The gains a controller of ``kind`` runs with from ``cfg`` ('smc-sign' is the SMC
    with its sign() switching term)."""
    if kind == 'pid':
        return cfg.pid
    if kind == 'smc-sign':
        return dataclasses.replace(cfg.smc, switching='sign')
    return cfg.smc


# The laws built in, by name (what a campaign's compiled kernel also knows); each is a
# ControlLaw like a user's, built by make_controller the same way.
BUILTIN_LAWS = {'smc': SlidingModeController, 'smc-sign': SlidingModeController,
                'pid': PidController, 'smc-literal': PaperLiteralController}


def available_laws() -> dict[str, str]:
    """``{name: where}`` of every law a controller may be named by: the built-in kinds, then
    the laws installed in the ``tvc.controllers`` entry-point group."""
    out = {name: f'{cls.__module__}:{cls.__qualname__} (built in)'
           for name, cls in BUILTIN_LAWS.items()}
    for name, ep in plugins.installed().items():
        out.setdefault(name, f'{ep.value} (entry point of {_distribution(ep)})')
    return out


def _distribution(ep) -> str:
    dist = getattr(ep, 'dist', None)
    return f'{dist.name} {dist.version}' if dist is not None else 'an unnamed distribution'


def resolve(name: str) -> type:
    """The law class ``name`` names (a built-in kind, an installed entry point or
    ``module:Class``), checked to keep the interface; LawError (one line) if it does not."""
    if not isinstance(name, str) or not name:
        raise LawError(f'controller {name!r}: expected a name')
    cls = BUILTIN_LAWS.get(name)
    if cls is not None:
        return cls
    cls = plugins.load_class(name)
    if cls is None:
        raise LawError(f'controller {name!r}: not one of '
                       + ', '.join(available_laws()) + "; or name one as 'module:Class'")
    _check_interface(name, cls)
    return cls


def check_name(name: str) -> str:
    """``name`` if it names a law (:func:`resolve`), else LawError."""
    resolve(name)
    return name


def check_hil_name(name: str) -> str:
    """``name`` if it may drive an actuator (every law but the diverging ``smc-literal``)."""
    resolve(name)
    if name not in HIL_CONTROLLER_KINDS and name in BUILTIN_LAWS:
        raise LawError(f'controller {name!r}: runs offline only (it diverges); one of '
                       + ', '.join(n for n in available_laws() if n != 'smc-literal')
                       + ", or 'module:Class'")
    return name


def _check_interface(name: str, cls: type) -> None:
    def refuse(why: str) -> None:
        raise LawError(f'controller {name!r}: class {cls.__module__}.{cls.__qualname__} does '
                       f'not keep the control-law interface: {why}')
    if not issubclass(cls, ControlLaw):
        refuse('not a subclass of tvc_core.controllers.ControlLaw')
    if cls.update is ControlLaw.update:
        refuse('it does not define update(y, ref)')
    for method in ('update', 'reset', 'resync', 'build', 'parameters'):
        if not callable(getattr(cls, method, None)):
            refuse(f'{method} is not callable')
    params = cls.Params
    if params is None:
        return
    section = cls.params_section
    taken = [f.name for f in dataclasses.fields(ChannelConfig)]
    if not (isinstance(section, str) and section.isidentifier()) or section in taken:
        refuse(f'params_section = {section!r}: expected a name other than '
               + ', '.join(taken))
    if not (isinstance(params, type) and dataclasses.is_dataclass(params)):
        refuse('Params is not a dataclass')
    for f in dataclasses.fields(params):
        if 'unit' not in f.metadata or 'description' not in f.metadata:
            refuse(f'Params.{f.name} is not declared with tvc_core.params.parameter()')
        type_name = f.type if isinstance(f.type, str) else getattr(f.type, '__name__', '')
        if type_name not in ('float', 'int', 'str', 'bool'):
            refuse(f'Params.{f.name} is of type {type_name or f.type!r}, not float, int, str '
                   'or bool')
    try:                            # its defaults must be inside its own ranges
        from_mapping(params, dataclasses.asdict(params()), f'{section}.')
    except ParameterError as exc:
        refuse(f'its default {exc}')


def make_controller(kind: str, cfg: ChannelConfig, period_s: float,
                    literal_gains: PaperGains | None = None, delay_samples: int = 1):
    """Build the law ``kind`` names (:func:`resolve`) for one channel: every law, built-in
    or a user's, through :meth:`ControlLaw.parameters` and :meth:`ControlLaw.build`."""
    cls = resolve(kind)
    context = LawContext(kind, cfg, period_s, delay_samples, literal_gains)
    try:
        return cls.build(context, cls.parameters(context))
    except (ParameterError, LawError):
        raise
    except Exception as exc:  # noqa: BLE001 - a user's law that cannot be built: one line
        raise LawError(f'controller {kind!r}: building it failed: {type(exc).__name__}: '
                       f'{" ".join(str(exc).split())}') from None
