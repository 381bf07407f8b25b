"""Start-up and shut-down of a tvc-hil node, the same for every executable.

As ``demos/demo_nodes_py`` does: ``rclpy.init()``, spin, catch ``KeyboardInterrupt`` and
``ExternalShutdownException``, then ``destroy_node()`` and ``try_shutdown()``. Three additions:

* DDS discovery stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the
  user set the variable (``SUBNET`` to span machines).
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

__all__ = ['run', 'ros_environment', 'FASTDDS_PROFILE']


FASTDDS_PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'fastdds.xml')


def ros_environment(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Defaults every tvc process runs with, unless the user set them, in ``env`` (this
    process's environment by default): DDS discovery on this machine only (``SUBNET`` to span
    machines), and the suite's Fast DDS profile (fastdds.xml: 50 ms heartbeats, so a sample a
    busy receiver missed is repaired rather than lost)."""
    env = os.environ if env is None else env
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', FASTDDS_PROFILE)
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
