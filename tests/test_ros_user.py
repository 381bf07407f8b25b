"""What a ROS 2 user types (issue #11): parameters given as integers, parameter files under a
namespace, the launch file's logic, and package manifests that declare every import."""

import rclpy
from rclpy.parameter import Parameter

from tvc_ros.params import ChannelConfig, declare, ParameterSet

from conftest import wait_until


def test_an_integer_given_for_a_floating_point_parameter_is_taken_as_that_number():
    """`-p duration_s:=20` or the launch argument `duration_s:=20`: rclpy would refuse an
    INTEGER for a DOUBLE parameter, and the plant would not start."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('tvc_int_params', context=ctx, parameter_overrides=[
            Parameter('duration_s', Parameter.Type.INTEGER, 20),
            Parameter('pitch.smc.k', Parameter.Type.INTEGER, 25),
            Parameter('steps', Parameter.Type.INTEGER, 7)])
        try:
            assert declare(node, 'duration_s', 0.0, 'd') == 20.0
            assert isinstance(node.get_parameter('duration_s').value, float)
            assert declare(node, 'steps', 1, 'an integer stays one') == 7
            ps = ParameterSet(node, ChannelConfig, 'pitch.', ChannelConfig(), sections=('smc',))
            assert ps.value.smc.k == 25.0
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_tvc_record_takes_ros2_bag_record_options():
    import re
    import pytest
    from tvc_bringup.cli import record_parameters
    from tvc_core.cli import build_parser
    from tvc_core.errors import UserError

    def params(*argv):
        return record_parameters(build_parser().parse_args(['record', *argv]))
    p = params('/tvc/reference', '/rosout', '-o', 'run', '--max-bag-size', '1000000',
               '--max-bag-duration', '60', '--storage-preset-profile', 'zstd_small',
               '--exclude-topics', '/tvc/a', '-x', '^/debug/', '--custom-data', 'rig=left')
    assert p['output'] == 'run' and p['topics'] == ['/tvc/reference', '/rosout']
    assert (p['max_bag_size'], p['max_bag_duration'], p['storage_preset_profile']) == \
        (1000000, 60, 'zstd_small')
    exclude = re.compile(p['exclude'])
    assert exclude.search('/tvc/a') and exclude.search('/debug/x')
    assert exclude.search('/parameter_events') and not exclude.search('/rosout')   # named
    assert not exclude.search('/tvc/ab') and p['custom_data'] == '{"rig": "left"}'
    everything = params('-a')
    assert everything['topics'] == [''] and everything['regex'] == ''
    assert re.match(r'rosbag2_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d$', everything['output'])
    assert params('-e', '^/tvc/').get('regex') == '^/tvc/'
    for bad in ((), ('-a', '/x'), ('/x', '--custom-data', 'novalue')):
        with pytest.raises(UserError):
            params(*bad)


def test_the_diagnostic_analyzers_group_every_status_the_nodes_publish():
    """tvc_bringup/config/diagnostics.yaml: each status of a rig (in any namespace) falls in
    exactly one group, each channel's in its own."""
    import re
    from pathlib import Path
    import yaml
    root = Path(__file__).resolve().parents[1]
    config = yaml.safe_load((root / 'tvc_bringup' / 'config' / 'diagnostics.yaml').read_text())
    groups = {name: [re.compile(r) for r in a['regex']]
              for name, a in config['/**']['ros__parameters'].items() if isinstance(a, dict)}
    expected = {'tvc_controller: pitch': 'pitch', 'tvc_plant: pitch': 'pitch',
                'tvc_controller: yaw': 'yaw', 'tvc_plant: yaw': 'yaw',
                'tvc_plant: drive': 'drive', 'tvc_controller: inputs': 'inputs',
                'tvc_autopilot': 'autopilot'}
    for ns in ('', 'left/', 'lab/right/'):
        for status, group in expected.items():
            found = [g for g, rs in groups.items() if any(r.search(ns + status) for r in rs)]
            assert found == [group], (ns + status, found)


# -- package manifests ---------------------------------------------------------------------

# rosdep keys of the Python packages imported (rosdistro's rosdep/python.yaml has the
# python3-* keys; the -pip ones are in rosdep/tvc-hil.yaml, for what it lacks)
IMPORT_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'mcap': 'python3-mcap-pip',
               'mcap_ros2': 'python3-mcap-ros2-support-pip',
               'foxglove': 'python3-foxglove-sdk-pip', 'websockets': 'python3-websockets',
               'can': 'python3-can-pip', 'canopen': 'python3-canopen-pip',
               'numba': 'python3-numba-pip', 'pyarrow': 'python3-pyarrow-pip',
               'dask': 'python3-dask-distributed-pip',
               'distributed': 'python3-dask-distributed-pip', 'tqdm': 'python3-tqdm-pip',
               'threadpoolctl': 'python3-threadpoolctl-pip'}
ROSDISTRO_SYSTEM_KEYS = {'python3-numpy', 'python3-scipy', 'python3-yaml', 'python3-matplotlib',
                         'python3-pytest', 'python3-websockets'}
# ROS 2 packages (a key is the package name); launch and launch_ros are not on PyPI
ROS_PACKAGES = {'rclpy', 'ament_index_python', 'builtin_interfaces', 'diagnostic_msgs',
                'rcl_interfaces', 'rosgraph_msgs', 'sensor_msgs', 'std_msgs', 'std_srvs',
                'trajectory_msgs', 'launch', 'launch_ros'}
# declared but not imported by a module of the package, and why
NOT_IMPORTED = {
    'tvc_bringup': {'tvc_plant_node', 'tvc_controller_node', 'tvc_autopilot_node',  # processes
                    'sensor_msgs', 'std_msgs', 'trajectory_msgs', 'diagnostic_msgs',
                    'rcl_interfaces'},           # the suite's types, imported by name
}
PACKAGES = ('tvc_core', 'tvc_ros', 'tvc_plant_node', 'tvc_controller_node',
            'tvc_autopilot_node', 'tvc_canopen_driver', 'tvc_bringup', 'tvc_campaign')


def _imports(package_dir):
    """Top-level modules a package's code imports (its modules and launch files; setup.py,
    which colcon runs with setuptools, aside), outside the standard library."""
    import ast
    import sys
    found = set()
    for path in package_dir.rglob('*.py'):
        if path.name == 'setup.py':
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split('.')[0])
    return {m for m in found if m not in sys.stdlib_module_names} - {package_dir.name}


def test_each_package_xml_declares_what_the_package_imports_with_keys_rosdep_knows():
    """`rosdep install --from-paths src` installs exactly what the code needs: every import
    is an exec_depend (by its rosdep key), every exec_depend is imported (or said why not),
    and every key is a ROS package, a rosdistro key or one of rosdep/tvc-hil.yaml."""
    from pathlib import Path
    import xml.etree.ElementTree as ET
    import yaml
    root = Path(__file__).resolve().parents[1]
    ours = set(yaml.safe_load((root / 'rosdep' / 'tvc-hil.yaml').read_text()))
    known = ROSDISTRO_SYSTEM_KEYS | ROS_PACKAGES | ours | set(PACKAGES)
    for package in PACKAGES:
        xml = ET.parse(root / package / 'package.xml').getroot()
        assert xml.findtext('name') == package
        declared = {d.text for d in xml.iter('exec_depend')}
        assert declared <= known, (package, declared - known)
        needed = set()
        for module in _imports(root / package):
            assert module in IMPORT_KEYS or module in known, \
                f'{package} imports {module}: give it a rosdep key in IMPORT_KEYS'
            needed.add(IMPORT_KEYS.get(module, module))
        assert needed <= declared, (package, 'not declared', needed - declared)
        assert declared - needed <= NOT_IMPORTED.get(package, set()), \
            (package, 'declared, never imported', declared - needed)
        assert {d.text for d in xml.iter('test_depend')} <= known


def test_a_renamed_node_in_a_namespace_renames_only_itself_not_its_polling_helper():
    """`-r __node:=` (launch's `name=`) and `-r __ns:=` move the node; its hidden polling node
    ignores the process's arguments (the graph held two /tvc_plant nodes) and resolves topics
    through its owner, so a polled subscription lands in the owner's namespace and remaps."""
    from sensor_msgs.msg import JointState
    from tvc_ros.node import TvcNode
    from tvc_ros.polling import Poller
    from tvc_ros.qos import topic_qos
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['x', '--ros-args', '-r', '__node:=left_plant',
                                  '-r', '__ns:=/lab', '-r', 'tvc/a:=tvc/b'])
    try:
        node = TvcNode('tvc_plant', context=ctx)
        poller = Poller(node)
        sub = poller.subscribe(JointState, 'tvc/a', topic_qos('/tvc/motor/joint_states'))
        assert sub.topic == '/lab/tvc/b'
        # the graph, once it holds both (discovery, even in one process, takes its time)
        wait_until(lambda: {('left_plant', '/lab'), ('_left_plant_poll', '/lab')} <= set(
            node.get_node_names_and_namespaces()), 30.0, lambda: (
            f'the graph: {node.get_node_names_and_namespaces()}'))
        names = node.get_node_names_and_namespaces()
        assert ('left_plant', '/lab') in names and ('_left_plant_poll', '/lab') in names
        assert not [n for n in names if n[0] == 'tvc_plant']
        poller.destroy()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
