"""The loop's QoS in both clock modes (tvc_ros.qos)."""

from rclpy.qos import HistoryPolicy, ReliabilityPolicy

from tvc_core.interface import LOCKSTEP_DEPTH, topic
from tvc_ros.qos import loop_topic_qos, spec_of


def test_lockstep_loop_topics_are_reliable_and_deep_and_realtime_ones_the_contracts():
    for name in ('/tvc/motor/joint_states', '/tvc/motor/torque_command', '/tvc/reference',
                 '/tvc/controller/state', '/tvc/sim/loads', '/clock'):
        lockstep = loop_topic_qos(name, True)
        # keep-last: no reader can hold the loop back; deep: a recorder may stall for seconds
        assert lockstep.history == HistoryPolicy.KEEP_LAST
        assert lockstep.reliability == ReliabilityPolicy.RELIABLE
        assert lockstep.depth == LOCKSTEP_DEPTH >= 10000
        if name != '/clock':
            assert spec_of(loop_topic_qos(name, False)) == topic(name).qos
