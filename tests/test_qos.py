"""The loop's QoS in both clock modes, and what the recorder subscribes with (tvc_ros.qos)."""

from rclpy.qos import HistoryPolicy, ReliabilityPolicy

from tvc_core.interface import LOCKSTEP, RELIABLE, SENSOR_DATA, topic
from tvc_ros.qos import accepting_all, loop_topic_qos, spec_of


def test_lockstep_loop_topics_are_reliable_and_keep_all_and_realtime_ones_the_contracts():
    for name in ('/tvc/motor/joint_states', '/tvc/motor/torque_command', '/tvc/reference',
                 '/tvc/controller/state', '/tvc/sim/loads'):
        lockstep = loop_topic_qos(name, True)
        assert lockstep.history == HistoryPolicy.KEEP_ALL
        assert lockstep.reliability == ReliabilityPolicy.RELIABLE
        assert spec_of(lockstep) == LOCKSTEP
        assert spec_of(loop_topic_qos(name, False)) == topic(name).qos


def test_the_recorder_keeps_all_only_where_every_publisher_does():
    # lockstep: the recorder's full history holds the writers back instead of losing samples
    assert accepting_all([LOCKSTEP, LOCKSTEP], 10000).history == HistoryPolicy.KEEP_ALL
    # a keep-last publisher beside it (a realtime rig, a foreign tool): keep-last, as before
    for offered in ([LOCKSTEP, RELIABLE], [RELIABLE], [SENSOR_DATA], []):
        qos = accepting_all(offered, 10000)
        assert qos.history == HistoryPolicy.KEEP_LAST and qos.depth == 10000, offered
    # a best-effort publisher makes the subscription best effort, and so keep-last
    mixed = accepting_all([LOCKSTEP, SENSOR_DATA], 10000)
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT
    assert mixed.history == HistoryPolicy.KEEP_LAST
