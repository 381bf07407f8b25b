"""Start-up and shut-down of a tvc-hil node, the same for every executable.

As ``demos/demo_nodes_py`` does: ``rclpy.init()``, spin, catch ``KeyboardInterrupt`` and
``ExternalShutdownException``, then ``destroy_node()`` and ``try_shutdown()``. Three additions:

* DDS stays on the loopback interface unless the user opens it (:func:`ros_environment`:
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` to span machines).
* Invalid parameters at start-up, or hardware that is not there or not as parameterised
  (a :class:`~tvc_core.errors.UserError`), end the process with one FATAL line naming the
  parameter (or the device) and exit status 2 -- no traceback.
* The executor is rclpy's EventsExecutor (a fraction of the SingleThreadedExecutor's CPU for a
  1 kHz loop; docs/ros2.md, Time). Its ``spin()`` in rclpy 7.1.6
  neither returns on SIGINT/SIGTERM nor on an exception in a callback, so it is spun in
  0.1 s slices with ``spin_until_future_complete``, which does both, and the signals are
  handled here rather than by rclpy. ``TVC_EXECUTOR=single`` selects the
  SingleThreadedExecutor instead.
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Callable, MutableMapping

import rclpy
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from tvc_core.errors import UserError
from tvc_core.params import ParameterError
from tvc_core.timing import realtime_priority

from .node import TvcNode

__all__ = ['run', 'ros_environment', 'dds_scope', 'FASTDDS_PROFILE', 'FASTDDS_SUBNET_PROFILE',
           'LOOPBACK', 'OPEN']

_HERE = os.path.dirname(os.path.abspath(__file__))
# the suite's Fast DDS profiles: loopback only (the default), and open to other hosts
FASTDDS_PROFILE = os.path.join(_HERE, 'fastdds.xml')
FASTDDS_SUBNET_PROFILE = os.path.join(_HERE, 'fastdds_subnet.xml')
LOOPBACK, OPEN = 'loopback', 'open'
# the discovery ranges that open the rig to other hosts on purpose
_OPEN_RANGES = ('SUBNET', 'SYSTEM_DEFAULT')
_PROFILE_OF = {LOOPBACK: FASTDDS_PROFILE, OPEN: FASTDDS_SUBNET_PROFILE}


def dds_scope(env: MutableMapping[str, str] | None = None) -> str:
    """:data:`LOOPBACK` unless ``env`` (this process's environment by default) opens DDS to
    other hosts (``ROS_AUTOMATIC_DISCOVERY_RANGE`` ``SUBNET`` or ``SYSTEM_DEFAULT``, or the
    subnet profile): then :data:`OPEN`. A profile of the user's own is theirs to judge and
    counts as open."""
    env = os.environ if env is None else env
    profile = env.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    if profile is not None:
        return LOOPBACK if os.path.abspath(profile) == FASTDDS_PROFILE else OPEN
    return OPEN if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') in _OPEN_RANGES else LOOPBACK


def ros_environment(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """The DDS settings every tvc process runs with, set in ``env`` (this process's environment
    by default) unless the user set them; idempotent, so a child started with the result keeps
    it.

    By default (``ROS_AUTOMATIC_DISCOVERY_RANGE`` unset or ``LOCALHOST``) DDS stays on the
    loopback interface: Fast DDS gets the suite's loopback profile (fastdds.xml: every socket
    on 127.0.0.1, no shared memory, discovery by unicast to 127.0.0.1) and the range
    ``SYSTEM_DEFAULT``, which lets rmw_fastrtps apply the profile as it is -- its own
    ``LOCALHOST`` mode adds a UDP transport on every interface. ``SUBNET`` (or
    ``SYSTEM_DEFAULT``) opens the rig to other hosts on purpose, with fastdds_subnet.xml. Both
    profiles send heartbeats every 50 ms, so a sample a busy receiver missed is repaired
    rather than lost. A ``FASTRTPS_DEFAULT_PROFILES_FILE`` of the user's own is left alone, and
    so is the range of an RMW other than Fast DDS."""
    env = os.environ if env is None else env
    if env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') not in ('', 'rmw_fastrtps_cpp'):
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        return env
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', _PROFILE_OF[dds_scope(env)])
    if os.path.abspath(env['FASTRTPS_DEFAULT_PROFILES_FILE']) == FASTDDS_PROFILE and \
            env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST') == 'LOCALHOST':
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return env


def _executor(kind: str | None = None):
    if (kind or os.environ.get('TVC_EXECUTOR', 'events')) == 'single':
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def run(make_node: Callable[[], TvcNode], name: str, args: list[str] | None = None,
        executor: str | None = None) -> int:
    """Create the node with ``make_node``, spin it until shutdown, clean up; exit status.

    SIGINT and SIGTERM end the spin through the node's ``finished`` future while the context
    is still valid, so the node's ``destroy_node()`` (the recorder takes what is still queued
    and closes the bag; every node writes its statistics) can still use it.
    ``executor='single'`` picks the SingleThreadedExecutor.
    """
    ros_environment()
    scheduling = realtime_priority()
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    rclpy.logging.get_logger(name).info(f'scheduling: {scheduling}')
    node = None
    status = 0
    stopped = {'signal': None}
    try:
        try:
            node = make_node()
        except (ParameterError, InvalidParameterValueException, InvalidParameterTypeException,
                ParameterException, ValueError, UserError) as exc:
            rclpy.logging.get_logger(name).fatal(f'refusing to start: {exc}')
            return 2
        executor = _executor(executor)
        executor.add_node(node)
        done = node.finished

        def stop(signum, frame):
            stopped['signal'] = signum
            if not done.done():
                done.set_result(0)
        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)
        # spun in slices: the EventsExecutor returns to Python (and so to the signal handler)
        # only between calls
        while rclpy.ok() and not done.done():
            executor.spin_until_future_complete(done, timeout_sec=0.1)
        status = int(done.result() or 0) if done.done() else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            # stopping: a second SIGINT (ros2 launch repeats a terminal's Ctrl-C) must not end
            # the process midway through its clean-up (the recorder closing its bag); ignored
            # from here on, through the interpreter's exit (SIGTERM and SIGKILL still end it)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def main_for(make_node: Callable[[], TvcNode], name: str, args: list[str] | None = None,
             executor: str | None = None) -> None:
    """The body of a node's ``main(args=None)``: ``args`` as ``rclpy.init`` takes them."""
    sys.exit(run(make_node, name, args=args, executor=executor))
