"""Golden-log regression: the sensor and reference messages of a recorded lockstep run, fed to a
fresh controller, give back exactly the torque commands that were recorded.

The log (tests/data/golden, 2 s of the robust scenario, seed 0) comes from
``scripts/make_golden``; a change to the controller that changes its commands fails here until
the log is regenerated on purpose. The ROS path (the same replay through the controller node)
is tested in test_ros_suite.py.
"""

from pathlib import Path

import numpy as np

from tvc_core.bag import BagReader, joint_state_arrays_many
from tvc_core.interface import motor_joint, nozzle_joint
from tvc_core.params import CHANNEL_NAMES
from tvc_core.reference import ReferenceSample
from tvc_core.scenarios import scenario
from tvc_core.sensors import SensorSample
from tvc_core.supervision import SupervisedController

GOLDEN = Path(__file__).parent / 'data' / 'golden'


def recorded(reader):
    arrays = joint_state_arrays_many(reader, ['/tvc/motor/joint_states',
                                              '/tvc/nozzle/joint_states',
                                              '/tvc/motor/torque_command'])
    refs = []
    for m in reader.decoded('/tvc/reference'):
        s = m.message.header.stamp
        p = m.message.points[0]
        refs.append((s.sec * 10**9 + s.nanosec, list(p.positions), list(p.velocities),
                     list(p.accelerations)))
    return arrays, sorted(refs)


def replayed_commands() -> tuple[np.ndarray, np.ndarray]:
    """The commands of a fresh controller fed the golden log's sensors and references, and
    the commands the log recorded, (samples, channels) each."""
    reader = BagReader(GOLDEN)
    (motor, nozzle, command), refs = (lambda a, r: ((a['/tvc/motor/joint_states'],
                                                     a['/tvc/nozzle/joint_states'],
                                                     a['/tvc/motor/torque_command']), r))(
        *recorded(reader))
    channels = scenario('robust').channels
    ctrls = [SupervisedController('smc', channels[ch], 1e-3) for ch in CHANNEL_NAMES]
    assert np.array_equal(motor[0], nozzle[0]) and np.array_equal(motor[0], command[0])
    mcols = [list(motor[1]).index(motor_joint(ch)) for ch in CHANNEL_NAMES]
    ncols = [list(nozzle[1]).index(nozzle_joint(ch)) for ch in CHANNEL_NAMES]
    ccols = [list(command[1]).index(motor_joint(ch)) for ch in CHANNEL_NAMES]
    out = np.zeros((len(motor[0]), len(CHANNEL_NAMES)))
    j = 0
    for i, ns in enumerate(motor[0]):
        while j < len(refs) and refs[j][0] <= ns:
            stamp, pos, vel, acc = refs[j]
            for c, cc in enumerate(ctrls):
                cc.set_reference(ReferenceSample(stamp * 1e-9, pos[c], vel[c], acc[c]))
            j += 1
        for c, cc in enumerate(ctrls):
            y = SensorSample(ns * 1e-9, motor[2][i, mcols[c]], nozzle[2][i, ncols[c]])
            out[i, c] = cc.step(y).torque_nm
    return out, command[4][:, ccols]


def test_golden_log_reproduces_the_recorded_commands():
    out, expected = replayed_commands()
    assert len(out) == 2001
    assert np.max(np.abs(expected)) > 0.05          # the log holds real commands
    assert np.array_equal(out, expected)


def test_golden_log_is_a_complete_rosbag2_bag():
    reader = BagReader(GOLDEN, strict=True)
    meta = reader.metadata
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    for name in ('/tvc/motor/joint_states', '/tvc/nozzle/joint_states', '/tvc/sim/joint_states',
                 '/tvc/motor/torque_command', '/tvc/controller/state', '/tvc/sim/loads',
                 '/clock'):
        assert counts[name] == 2001, name
    assert counts['/tvc/reference'] == 201
    decoded = sum(1 for _ in reader.decoded())
    assert decoded == meta['message_count'] == sum(counts.values())
