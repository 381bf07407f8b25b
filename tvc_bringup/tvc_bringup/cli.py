"""The ``tvc`` verbs this package adds (``tvc.verbs`` entry points): hil, replay, record."""

from __future__ import annotations

from .hil import verb_hil
from .replay import verb_replay

__all__ = ['verb_hil', 'verb_replay', 'verb_record']


def verb_record(subparsers) -> None:
    p = subparsers.add_parser(
        'record', help='record topics into a rosbag2 (mcap) bag until Ctrl-C',
        description='Record topics (all by default) as serialized messages into a rosbag2 '
        'bag directory, like ros2 bag record -s mcap; Ctrl-C closes the bag.')
    p.add_argument('output', help='bag directory to create')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    p.add_argument('--use-sim-time', action='store_true', help='stamp with /clock time')
    p.set_defaults(func=_run_record)


def _run_record(args) -> int:
    from tvc_ros.runner import run
    from .recorder import RecorderNode
    ros_args = ['--ros-args', '-p', f'output:={args.output}']
    if args.topics:
        ros_args += ['-p', f'topics:={list(args.topics)!r}'.replace("'", '"')]
    if args.use_sim_time:
        ros_args += ['-p', 'use_sim_time:=true']
    return run(RecorderNode, 'tvc_recorder', args=['tvc'] + ros_args)
