"""Launch the tvc-hil suite on a machine with ROS 2 Jazzy installed (ros2 launch).

    ros2 launch tvc_bringup tvc_hil.launch.py                       # realtime, recorded
    ros2 launch tvc_bringup tvc_hil.launch.py clock_mode:=lockstep duration_s:=20.0
    ros2 launch tvc_bringup tvc_hil.launch.py plant:=false          # a real drive instead
    ros2 launch tvc_bringup tvc_hil.launch.py namespace:=left       # a second rig beside one

Each node reads its parameter file from its package's share/config (the robust scenario;
``tvc params NODE --scenario S`` prints the others; the files are keyed ``/**``, so they apply
in any namespace and under any ``name``). ``record:=true`` starts the suite's recorder
(``recorder:=rosbag2`` uses ``ros2 bag record -s mcap`` instead; ``record:=false`` starts
neither) into a new ``bags/<run>`` of the working directory unless ``bag:=DIR``, with the
scenario in its custom data so ``tvc report`` judges it. In a ``namespace`` every node, topic
and service moves under it, /clock becomes ``<namespace>/clock`` (the nodes' time source
subscribes to the absolute /clock), and the recorder keeps the rig's topics and /diagnostics.

A lockstep run ends when the plant has simulated ``duration_s``: the other nodes are stopped,
then the recorder, which closes the bag. A node that exits on its own before that stops the
rig, and launch exits with status 1 after one line naming it; it exits 0 only if every process
did. What starts and how it ends is decided in tvc_bringup.launch_plan. Without ROS 2's launch
(as on the PyPI-only machines), ``tvc hil`` does the same with plain processes.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, OpaqueFunction,
                            RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import matches_action
from launch.events.process import ShutdownProcess
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from tvc_bringup.launch_plan import ARGUMENTS, plan_rig, RigSupervisor, ROSBAG2


def _config_dir(package: str) -> str:
    return os.path.join(get_package_share_directory(package), 'config')


def _rig(context):
    plan = plan_rig({a.name: LaunchConfiguration(a.name).perform(context) for a in ARGUMENTS},
                    _config_dir)
    # the rig's /clock: 'clock' resolves in the node's namespace ('/clock' in none)
    remappings = [('/clock', 'clock')]
    actions = {}
    for node in plan.nodes:
        files = [os.path.join(_config_dir(node.config[0]), node.config[1])] if node.config \
            else []
        actions[node.name] = Node(package=node.package, executable=node.executable,
                                  name=node.name, namespace=plan.namespace or None,
                                  remappings=remappings, parameters=[*files, node.parameters],
                                  output='screen')
    if plan.rosbag2_cmd:
        actions[ROSBAG2] = ExecuteProcess(cmd=list(plan.rosbag2_cmd), name=ROSBAG2,
                                          output='screen')
    supervisor = RigSupervisor(plan.processes, ends_with=plan.ends_with, last=plan.recorder)
    names = {id(action): name for name, action in actions.items()}

    def on_exit(event, exit_context):
        step = supervisor.exited(names[id(event.action)], event.returncode,
                                 exit_context.is_shutdown)
        if step.error:
            raise RuntimeError(step.error)      # launch logs it in one line and exits 1
        return [EmitEvent(event=ShutdownProcess(process_matcher=matches_action(actions[n])))
                for n in step.stop]
    return [RegisterEventHandler(OnProcessExit(on_exit=on_exit)), *actions.values()]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(a.name, default_value=a.default, description=a.description,
                               **({'choices': list(a.choices)} if a.choices else {}))
         for a in ARGUMENTS] + [OpaqueFunction(function=_rig)])
