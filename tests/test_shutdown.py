"""A node that stops keeps what it published: it waits, within a bound, for its reliable readers
to acknowledge it before its writers go away.

A reliable sample that a reader has not acknowledged is still in the writer's history, and is
repaired from there; destroying the writer loses it. That is the end of every realtime run: the
controller's last commands and the plant's last samples go out while a busy recorder is behind,
and then the node is stopped, before the recorder. The test freezes the reader (SIGSTOP) while
a node's last samples go out, stops the node, and lets the reader go on once the node has exited
or half the node's bound has passed: a node that does not wait has exited by then (its writer's
samples gone with it: the reader gets none of them), a node that waits gets the acknowledgements
it waits for.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time

from tvc_ros.node import SHUTDOWN_ACK_TIMEOUT_S


BURST = 200          # 1 kB samples: more than a frozen reader's transport keeps for it
TOPIC = '/tvc_test/burst'

PUBLISHER = f'''
import signal, sys
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from tvc_ros.node import TvcNode
from tvc_ros.runner import run


class Burst(TvcNode):
    """Publishes {BURST} reliable samples on SIGUSR1, then waits to be stopped."""

    def __init__(self):
        super().__init__('burst')
        self.pub = self.create_publisher(String, {TOPIC!r}, QoSProfile(
            depth={BURST}, reliability=ReliabilityPolicy.RELIABLE))
        self.go = self.matched = False
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, 'go', True))
        self.create_timer(0.02, self.tick)

    def tick(self):
        if not self.matched and self.pub.get_subscription_count():
            self.matched = True
            print('matched', flush=True)
        if self.go:
            self.go = False
            sample = String(data='x' * 1000)
            for _ in range({BURST}):
                self.pub.publish(sample)
            print('sent', flush=True)


sys.exit(run(Burst, 'burst'))
'''

SUBSCRIBER = f'''
import signal
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from tvc_ros.runner import ros_environment

ros_environment()
rclpy.init()
node = rclpy.create_node('burst_reader')
received = []


def on_sample(_):
    received.append(1)
    if len(received) == {BURST}:
        print('all', flush=True)


sub = node.create_subscription(String, {TOPIC!r}, on_sample, QoSProfile(
    depth={BURST}, reliability=ReliabilityPolicy.RELIABLE))
stop = []
signal.signal(signal.SIGINT, lambda *_: stop.append(1))
matched = False
while not stop:
    rclpy.spin_once(node, timeout_sec=0.05)
    if not matched and sub.get_publisher_count():
        matched = True
        print('matched', flush=True)
print(len(received), flush=True)
'''


def _start(code: str) -> subprocess.Popen:
    """The process, with a thread handing its stdout lines to ``proc.lines`` (a queue), so
    that waiting for a line has a timeout even when the process prints nothing."""
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    proc.lines = queue.Queue()
    threading.Thread(target=lambda: [proc.lines.put(line) for line in proc.stdout],
                     daemon=True).start()
    return proc


def _line(proc: subprocess.Popen, want: str, timeout_s: float) -> bool:
    """Whether the process printed the line ``want`` within ``timeout_s`` (the lines before
    it are passed over)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = proc.lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            break
        if line.strip() == want:
            return True
    return False


def _wait_line(proc: subprocess.Popen, want: str, timeout_s: float) -> None:
    if _line(proc, want, timeout_s):
        return
    proc.kill()
    proc.wait()
    raise AssertionError(f'no {want!r} from the process in {timeout_s:g} s: '
                         f'{proc.stderr.read()[-2000:]}')


def _stopping_publisher_with_frozen_reader(resume: bool):
    """Publish a burst while the reader is frozen, stop the publisher as tvc hil does (SIGINT),
    let the reader go on (if ``resume``) 0.5 s after the publisher has exited, or when half its
    bound has passed, whichever comes first; (samples received, seconds the publisher took to
    exit, its log)."""
    reader = _start(SUBSCRIBER)
    publisher = _start(PUBLISHER)
    try:
        _wait_line(publisher, 'matched', 60.0)
        _wait_line(reader, 'matched', 60.0)     # the reader's side of the match, too
        reader.send_signal(signal.SIGSTOP)
        publisher.send_signal(signal.SIGUSR1)
        _wait_line(publisher, 'sent', 30.0)
        t_stop = time.monotonic()
        publisher.send_signal(signal.SIGINT)
        if resume:
            try:
                publisher.wait(timeout=SHUTDOWN_ACK_TIMEOUT_S / 2)
                time.sleep(0.5)             # gone: so is its writer's shared memory, by now
            except subprocess.TimeoutExpired:
                pass                        # waiting, as it should
            reader.send_signal(signal.SIGCONT)
        publisher.wait(timeout=30.0)
        took_s = time.monotonic() - t_stop
        reader.send_signal(signal.SIGCONT)
        # whatever is still on its way: until the whole burst is in, where the publisher waited
        # for it (a busy reader may take its time); a second where it did not
        _line(reader, 'all', 30.0 if resume else 1.0)
        reader.send_signal(signal.SIGINT)
        reader.wait(timeout=30.0)
        count = reader.lines.get(timeout=10.0)
        while not count.strip().isdigit():      # 'all', if it came after the second
            count = reader.lines.get(timeout=10.0)
        return int(count), took_s, publisher.stderr.read()
    finally:
        for proc in (reader, publisher):
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
                proc.wait()


def test_a_stopping_node_waits_for_a_busy_reader_and_loses_nothing():
    received, took_s, log = _stopping_publisher_with_frozen_reader(resume=True)
    assert received == BURST, (f'the reader got {received} of the {BURST} samples the node '
                               f'published before it was stopped; its log: {log[-1000:]}')
    assert took_s < SHUTDOWN_ACK_TIMEOUT_S + 10.0


def test_a_stopping_node_waits_no_longer_than_its_bound_and_says_what_may_be_lost():
    received, took_s, log = _stopping_publisher_with_frozen_reader(resume=False)
    assert took_s < SHUTDOWN_ACK_TIMEOUT_S + 10.0, f'the node took {took_s:.1f} s to stop'
    assert TOPIC in log and 'not acknowledged' in log, log[-1000:]
