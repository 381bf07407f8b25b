"""The paper's three experiments (Sec. IV) as ready-made two-channel configurations.

* ``step``: 1 deg step, Bn = 0, no dead-zone, no disturbance (Fig. 4).
* ``sine``: 6 deg amplitude, 8 s period, 20 s, Bn = 5 N m/rad (Figs. 5-7).
* ``step-0.1``, ``step-0.5``: the ``step`` experiment at 0.1 deg and 0.5 deg, held for 3 s: the
  small steps an actuator is accepted on (response time, rise, and hunting over the hold;
  docs/acceptance.md).
* ``robust``: ``sine`` plus the dead-zone U- = -15, U+ = 20 N m and w = 10 sin(t) N m for
  5 s <= t <= 10 s (Figs. 8-10).

Both channels run the experiment; yaw mirrors pitch (the opposite sign of reference) so the two
are told apart in plots, and each channel has its own sensor noise.
"""

from __future__ import annotations

import dataclasses
import math

from .controllers import PaperGains
from .params import (ActuatorParams, ChannelConfig, DisturbanceParams, ReferenceParams,
                     SensorParams, CHANNEL_NAMES)

__all__ = ['SCENARIOS', 'Scenario', 'scenario']

SCENARIOS = ('step', 'sine', 'robust', 'step-0.1', 'step-0.5')
# the small steps: amplitude [deg] of each; they last long enough for a hold of 2 s after 1 s
SMALL_STEPS_DEG = {'step-0.1': 0.1, 'step-0.5': 0.5}
SMALL_STEP_DURATION_S = 3.0


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A named experiment: per-channel configurations, duration and the paper's own gains."""

    name: str
    channels: dict
    duration_s: float
    literal_gains: PaperGains
    description: str


def scenario(name: str, sensors: str = 'realistic') -> Scenario:
    """The configuration of experiment ``name`` with ``sensors`` ('realistic' or 'ideal')."""
    if name not in SCENARIOS:
        raise ValueError(f'scenario {name!r}: not one of {", ".join(SCENARIOS)}')
    sens = SensorParams(model=sensors)
    if name == 'step' or name in SMALL_STEPS_DEG:
        act = ActuatorParams(nozzle_stiffness_nm_per_rad=0.0)
        dist = DisturbanceParams()
        size_deg = SMALL_STEPS_DEG.get(name, 1.0)
        ref = ReferenceParams(profile='step', amplitude_rad=math.radians(size_deg))
        duration, gains = (1.0 if name == 'step' else SMALL_STEP_DURATION_S), PaperGains.step()
        text = ('1 deg step, Bn = 0, no dead-zone or disturbance (paper Fig. 4)' if name == 'step'
                else f'{size_deg:g} deg step held {duration:g} s, otherwise as step')
    else:
        ref = ReferenceParams(profile='sine', amplitude_rad=math.radians(6.0), period_s=8.0)
        duration, gains = 20.0, PaperGains.continuous()
        if name == 'sine':
            act = ActuatorParams(nozzle_stiffness_nm_per_rad=5.0)
            dist = DisturbanceParams()
            text = '6 deg, 8 s sine over 20 s, Bn = 5 N m/rad (paper Figs. 5-7)'
        else:
            act = ActuatorParams(nozzle_stiffness_nm_per_rad=5.0, deadzone_upper_nm=20.0,
                                 deadzone_lower_nm=-15.0)
            dist = DisturbanceParams(amplitude_nm=10.0, frequency_hz=1.0 / (2.0 * math.pi),
                                     start_s=5.0, end_s=10.0)
            text = ('sine plus dead-zone -15/+20 N m and w = 10 sin(t) N m on 5-10 s '
                    '(paper Figs. 8-10)')
    channels = {}
    for i, ch in enumerate(CHANNEL_NAMES):
        sign = 1.0 if i == 0 else -1.0
        channels[ch] = ChannelConfig(
            actuator=act, disturbance=dist, sensors=sens,
            reference=dataclasses.replace(ref, amplitude_rad=sign * ref.amplitude_rad))
    return Scenario(name, channels, duration, gains, text)
