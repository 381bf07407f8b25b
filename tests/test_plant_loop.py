"""The plant node's loop without ROS (tvc_core.plant_loop): when a realtime tick catches up and
when it stalls, what each tick publishes, and the lockstep pipeline with its retransmission."""

import math

from hypothesis import given, strategies as st
import numpy as np

from tvc_core.authority import session_token
from tvc_core.cdr import decode_joint_state, JointStateEncoder
from tvc_core.interface import (CLOCK_TOPIC, motor_joint, MOTOR_STATES_TOPIC,
                                NOZZLE_STATES_TOPIC, SIM_LOADS_TOPIC, SIM_STATES_TOPIC)
from tvc_core.params import CHANNEL_NAMES, DriveParams, InputParams
from tvc_core.plant_loop import PlantLoop
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate
from tvc_core.timing import CycleSchedule, LoopStats, TickPlan

PERIOD_NS = 1_000_000
MOTORS = [motor_joint(c) for c in CHANNEL_NAMES]


@given(st.integers(0, 50), st.integers(1, 20), st.integers(-PERIOD_NS, 0))
def test_a_tick_takes_what_it_owes_and_a_late_one_past_the_stall_limit_stalls(
        late, stall_periods, early_ns):
    """Due samples are taken, the late ones to catch up; ``stall_periods`` or more late ones
    pass unseen and only the sample due now is taken; a tick before its sample takes none."""
    schedule = CycleSchedule(10 * PERIOD_NS, PERIOD_NS)
    assert schedule.plan(10 * PERIOD_NS - 1, stall_periods) == TickPlan(0, 0)
    now = (10 + late) * PERIOD_NS + (PERIOD_NS + early_ns) // 2
    plan = schedule.plan(now, stall_periods)
    assert plan.unseen + plan.taken == late + 1 == schedule.owed(now)
    assert plan == (TickPlan(late, 1) if late >= stall_periods else TickPlan(0, late + 1))


def loop(lockstep=False, stall_periods=None, configs=None):
    drive = DriveParams() if stall_periods is None else DriveParams(stall_periods=stall_periods)
    configs = configs or list(scenario('step').channels.values())
    return PlantLoop(configs, PERIOD_NS * 1e-9, 0, 64, drive, InputParams(), '', lockstep,
                     '/tvc_plant/drive', session_token('/tvc_plant'))


class Published(list):
    def __call__(self, topic, data):
        self.append((topic, data))

    def stamps(self, topic):
        return [decode_joint_state(d, topic).stamp_ns for t, d in self if t == topic]


CONTROLLER = session_token('/tvc_controller')


def command(stamp_ns, torques):
    return JointStateEncoder(MOTORS, CONTROLLER).encode(stamp_ns, effort=list(torques))


def test_a_late_tick_catches_up_on_every_sample_it_owes_each_at_its_due_time():
    plant = loop(stall_periods=10)
    plant.start_realtime(5 * PERIOD_NS, epoch_ns=5 * PERIOD_NS)
    out = Published()
    assert not plant.realtime_tick(5 * PERIOD_NS - 1, 0.0, lambda: [], out)     # early
    assert plant.early_ticks == 1 and not out
    assert plant.realtime_tick(8 * PERIOD_NS + 10, 1.0, lambda: [], out)        # 3 late
    for topic in (MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC, SIM_STATES_TOPIC, SIM_LOADS_TOPIC):
        assert out.stamps(topic) == [k * PERIOD_NS for k in (5, 6, 7, 8)], topic
    assert [t for t, _ in out[:4]] == [MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC,
                                       SIM_STATES_TOPIC, SIM_LOADS_TOPIC]
    assert (plant.caught_up, plant.step_index, plant.published) == (3, 4, 4)
    assert plant.drive.stalls == 0


def test_a_stall_passes_unseen_with_the_torque_off_and_the_drive_resynchronises():
    """20 samples late with a stall limit of 10: they are integrated with zero torque and not
    published; the sample due now is; the drive counts the stall and drops commands that
    answer samples from before it."""
    plant = loop(stall_periods=10)
    plant.start_realtime(0, epoch_ns=0)
    out = Published()
    assert plant.realtime_tick(0, 0.0, lambda: [], out)
    plant.drive.offer(command(0, (1.0, -1.0)), 0.0)
    assert plant.drive.answered(0)
    plant.realtime_tick(20 * PERIOD_NS, 0.5, lambda: [], out)
    assert out.stamps(MOTOR_STATES_TOPIC) == [0, 20 * PERIOD_NS]
    assert plant.step_index == 21 and plant.caught_up == 0 and plant.drive.stalls == 1
    loads = [decode_joint_state(d, 'loads') for t, d in out if t == SIM_LOADS_TOPIC][-1]
    assert loads.position[0] == loads.position[5] == 0.0   # applied: the old command is not
    x = [c.plant.x for c in plant.channels]
    reference = loop(stall_periods=10)                    # 21 samples with the torque off
    for k in range(21):
        reference.integrate(k * PERIOD_NS, (0.0, 0.0), k * PERIOD_NS * 1e-9)
    assert x == [c.plant.x for c in reference.channels]


def test_lockstep_is_tvc_sims_loop_when_each_sample_is_answered():
    """Lockstep with the sim's own commands as the answers: the plant's sensor samples are the
    sim's, to the bit; a sample waits for its answer and is published again on resend."""
    sc = scenario('step')
    run = simulate(sc.channels, duration_s=0.05, seed=0)
    plant = loop(lockstep=True, configs=list(sc.channels.values()))
    plant.start_lockstep(0.05)
    out, stats = Published(), LoopStats(PERIOD_NS * 1e-9)
    progress = plant.lockstep_advance(out, stats)
    assert progress.published and not progress.done
    # step 0, the interval from it (no command before it: torque off), step 1, its loads
    sample = [MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC, SIM_STATES_TOPIC, CLOCK_TOPIC]
    assert [t for t, _ in out] == sample + sample + [SIM_LOADS_TOPIC]
    assert plant.waiting_steps() == [0, 1]
    before = len(out)
    plant.resend(out)
    assert [t for t, _ in out[before:]] == [MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC] * 2
    k = 0
    while not progress.done:
        torques = [run.channels[c].command_nm[k] for c in CHANNEL_NAMES]
        plant.drive.offer(command(k * PERIOD_NS, torques), 0.0)
        progress = plant.lockstep_advance(out, stats)
        k += 1
    motor = [decode_joint_state(d, 'motor') for t, d in out if t == MOTOR_STATES_TOPIC]
    motor = {m.stamp_ns: m.position for m in motor}
    assert len(motor) == len(run.channels['pitch'].t)
    for i, c in enumerate(CHANNEL_NAMES):
        got = np.array([motor[s][i] for s in sorted(motor)])
        assert np.array_equal(got, run.channels[c].measured[:, 0]), c
    assert math.isclose(stats.report()['iterations'], len(motor))
