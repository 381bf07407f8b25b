"""``tvc replay`` with ros2 bag play's flags (issue #11): ``--clock HZ`` alone owns /clock and
only moves forward, ``-p`` starts paused and the player's services step and resume it,
``--remap``, ``--exclude-topics``, ``--start-offset`` and ``--qos-profile-overrides-path``.

The bag is made here: a lockstep-like recording with its own /clock, dated by a log-time
offset as the recorder now writes on simulation time.
"""

import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

from tvc_bringup.replay import PlaybackClock
from tvc_core.bag import BagWriter, LOG_TIME_OFFSET_KEY
from tvc_core.interface import RELIABLE

from conftest import wait_until

OFFSET_NS = 1_700_000_000 * 10 ** 9      # the wall clock at simulation time 0
STEPS = 100                              # 1 s of simulation at 100 Hz


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp('replay') / 'sim'
    with BagWriter(out, custom_data={LOG_TIME_OFFSET_KEY: str(OFFSET_NS)}) as w:
        w.add_topic('/clock', 'rosgraph_msgs/msg/Clock', RELIABLE)
        w.add_topic('/chatter', 'std_msgs/msg/String', RELIABLE)
        for k in range(STEPS):
            t = k * 10_000_000
            w.write_message('/clock', {'clock': {'sec': t // 10 ** 9, 'nanosec': t % 10 ** 9}},
                            log_time_ns=OFFSET_NS + t, publish_time_ns=OFFSET_NS + t)
            w.write_message('/chatter', {'data': str(k)}, log_time_ns=OFFSET_NS + t,
                            publish_time_ns=OFFSET_NS + t)
    return out


@pytest.fixture
def listener():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('replay_listener', context=ctx)
    got = {'/clock': [], '/chatter': [], '/other': []}
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Clock, '/clock', lambda m: got['/clock'].append(
        m.clock.sec * 10 ** 9 + m.clock.nanosec), qos)
    for topic in ('/chatter', '/other'):
        node.create_subscription(String, topic, lambda m, t=topic: got[t].append(m.data), qos)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_while(proc, until, seconds=60.0):
        """Spin while the replay runs, then until ``until()`` (what it sent is all in: a busy
        machine delivers late) or 10 s."""
        end = time.monotonic() + seconds
        while proc.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 10.0
        while not until() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
    yield node, ex, got, spin_while
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def matched(node, ex, topics):
    """Until this listener's subscriptions to ``topics`` have matched a publisher each:
    discovery on a loaded machine can take seconds, and a volatile topic's messages sent
    before it are not delivered."""
    def unmatched():
        return [t for t in topics if not any(
            s.get_publisher_count() for s in node.subscriptions if s.topic_name == t)]
    wait_until(lambda: not unmatched(), 30.0, lambda: f'no publisher matched on {unmatched()}',
               step=lambda: ex.spin_once(timeout_sec=0.05))


def resume_once_found(node, ex, topics):
    """Resume a replay started paused (-p) once this listener has matched its publishers of
    ``topics``."""
    resume = node.create_client(Trigger, '/tvc_replay/resume')
    assert resume.wait_for_service(timeout_sec=30.0)
    matched(node, ex, topics)
    # the publisher's side of the match, which this process cannot see: a second more
    for _ in range(20):
        ex.spin_once(timeout_sec=0.05)
    ex.spin_until_future_complete(resume.call_async(Trigger.Request()), timeout_sec=5.0)


def replay(*args):
    return subprocess.Popen([sys.executable, '-m', 'tvc_core.cli', 'replay', *args,
                             '--disable-keyboard-controls'], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_clock_is_the_playback_clock_alone_and_only_moves_forward(bag, listener):
    node, ex, got, spin_while = listener
    proc = replay(str(bag), '--clock', '100', '--start-delay', '0', '-p')
    resume_once_found(node, ex, ['/clock', '/chatter'])
    spin_while(proc, lambda: len(got['/chatter']) >= STEPS)
    out, err = proc.communicate()
    assert proc.returncode == 0, err
    assert 'replayed 100 messages' in out and '/clock: not replayed' in err
    stamps = got['/clock']
    assert len(stamps) >= 20, stamps                      # ~100 Hz over the 1 s of the bag
    assert all(b > a for a, b in zip(stamps, stamps[1:])), 'the clock went backwards'
    # simulation time (log time - the bag's offset), not the wall-clock dates of the log,
    # and it stops with the last message (at 0.99 s)
    assert 0 <= stamps[0] and stamps[-1] <= 1_050_000_000
    assert got['/chatter'] == [str(k) for k in range(STEPS)]


def test_start_paused_steps_and_resumes_through_the_player_services(bag, listener):
    node, ex, got, spin_while = listener
    proc = replay(str(bag), '-p', '--start-delay', '1', '--topics', '/chatter')
    clients = {n: node.create_client(Trigger, f'/tvc_replay/{n}')
               for n in ('play_next', 'resume', 'is_paused')}

    def call(name):
        assert clients[name].wait_for_service(timeout_sec=20.0), name
        future = clients[name].call_async(Trigger.Request())
        ex.spin_until_future_complete(future, timeout_sec=5.0)
        return future.result()
    assert call('is_paused').success is True
    matched(node, ex, ['/chatter'])
    time.sleep(1.5)                                        # past the start delay: still paused
    for _ in range(20):
        ex.spin_once(timeout_sec=0.05)
    assert got['/chatter'] == []
    for _ in range(3):
        assert call('play_next').success
    # the three, then a second more for any that should not come
    wait_until(lambda: len(got['/chatter']) >= 3, 10.0, lambda: f'got {got["/chatter"]}',
               step=lambda: ex.spin_once(timeout_sec=0.05))
    for _ in range(20):
        ex.spin_once(timeout_sec=0.05)
    assert got['/chatter'] == ['0', '1', '2']
    assert call('resume').success and call('is_paused').success is False
    spin_while(proc, lambda: len(got['/chatter']) >= STEPS)
    assert proc.wait() == 0
    assert got['/chatter'] == [str(k) for k in range(STEPS)]


def test_remap_exclude_start_offset_and_qos_overrides(bag, listener, tmp_path):
    node, ex, got, spin_while = listener
    overrides = tmp_path / 'qos.yaml'
    overrides.write_text('/chatter: {reliability: reliable, durability: volatile, '
                         'history: keep_last, depth: 500}\n')
    proc = replay(str(bag), '--remap', '/chatter:=/other', '--exclude-topics', '/clock',
                  '--start-offset', '0.5', '--qos-profile-overrides-path', str(overrides),
                  '--start-delay', '0', '-p')
    resume_once_found(node, ex, ['/other'])
    assert node.count_publishers('/chatter') == 0
    spin_while(proc, lambda: len(got['/other']) >= STEPS - 50)
    out, err = proc.communicate()
    assert proc.returncode == 0, err
    assert got['/chatter'] == [] and got['/clock'] == []
    assert got['/other'] == [str(k) for k in range(50, STEPS)]
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/chatter: {reliability: sometimes}\n')
    proc = replay(str(bag), '--qos-profile-overrides-path', str(bad))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and err.count('\n') == 1 and 'reliability' in err


def test_the_playback_clock_pauses_steps_and_changes_rate_without_going_back():
    clock = PlaybackClock(1000, rate=2.0, paused=True)
    assert clock.now_ns() == 1000
    assert clock.play_next() and clock.wait_until(5_000_000) and clock.now_ns() == 5_000_000
    clock.resume()
    time.sleep(0.01)
    t = clock.now_ns()
    assert t >= 5_000_000 + 10_000_000                     # rate 2: 10 ms of wall, 20 of bag
    clock.set_rate(0.5)
    clock.jump(0)                                          # a jump back is ignored
    assert clock.now_ns() >= t


def test_the_summary_gives_the_rate_achieved_and_falling_behind_is_said_once(tmp_path):
    """A dense bag (20,000 messages over 2 s): at -r 1 the bag's timing is kept, and the last
    line says so; at -r 1000 (2 ms asked) no machine keeps up: one warning says by how much
    it fell behind, and the last line gives the rate it reached."""
    out = tmp_path / 'dense'
    with BagWriter(out) as w:
        w.add_topic('/chatter', 'std_msgs/msg/String', RELIABLE)
        for k in range(20_000):
            w.write_message('/chatter', {'data': str(k)}, log_time_ns=OFFSET_NS + k * 100_000,
                            publish_time_ns=OFFSET_NS + k * 100_000)
    for rate in ('1', '1000'):
        proc = replay(str(out), '-r', rate, '--start-delay', '0')
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 0, stderr
        summary = stdout.strip().splitlines()[-1]
        assert summary.startswith(f'replayed 20000 messages from {out}: 2.000 s of the bag in ')
        achieved = float(summary.split(', rate ')[1].split()[0])
        assert f'(-r {rate}), at most ' in summary and summary.endswith(' ms behind its timing')
        behind = [line for line in stderr.splitlines() if 'cannot keep up' in line]
        if rate == '1':
            assert 0.95 < achieved < 1.01, summary
        else:
            assert achieved < 1000.0 and len(behind) == 1, stderr
            assert behind[0].startswith('warning: cannot keep up with -r 1000: ')
            assert " ms behind the bag's timing " in behind[0]
