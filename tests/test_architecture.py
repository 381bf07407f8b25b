"""The architecture holds: modules depend one way, the science never imports ROS.

Every import in every package's modules is read from the source (top-level and inside
functions alike: a cycle closed by a deferred import is still a cycle) and checked against the
layering: tvc_core (ROS-free) <- tvc_ros <- the node packages <- tvc_bringup, and tvc_core <-
tvc_campaign (ROS-free too; nothing imports it: ``tvc campaign`` finds it as an entry point).
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in ROOT.glob('tvc_*/tvc_*/__init__.py'))
# a package may import only the packages of the layers below it: the bring-up, which starts
# the nodes, sits above them
LAYER = {'tvc_core': 0, 'tvc_ros': 1, 'tvc_campaign': 1, 'tvc_bringup': 3}
ROS_FREE = ('tvc_core', 'tvc_campaign')
# (ament_index_python, a file search for installed message definitions, may be used by
# bag/definitions.py)
ROS = ('rclpy', 'rosidl', 'rcl_interfaces', 'std_msgs', 'sensor_msgs', 'trajectory_msgs',
       'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces', 'std_srvs', 'launch',
       'launch_ros')


def modules():
    """{dotted module name: path} of every module of every package."""
    out = {}
    for pkg in PACKAGES:
        base = ROOT / pkg / pkg
        for path in base.rglob('*.py'):
            rel = path.relative_to(ROOT / pkg).with_suffix('')
            parts = list(rel.parts)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            out['.'.join(parts)] = path
    return out


def imports(name, path, known):
    """The modules of ``known`` that module ``name`` imports, anywhere in it."""
    tree = ast.parse(path.read_text(encoding='utf-8'))
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')
                anchor = anchor[:len(anchor) - node.level + 1]
                base = '.'.join(anchor + ([base] if base else []))
            targets = [base] + [f'{base}.{a.name}' for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition('.')[0]
            if t and t != name:
                found.add(t)
    return found


def external_imports(path):
    tree = ast.parse(path.read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name.split('.')[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            yield node.module.split('.')[0]


MODULES = modules()
GRAPH = {name: imports(name, path, MODULES) for name, path in MODULES.items()}


def test_the_packages_are_found():
    assert {'tvc_core', 'tvc_ros', 'tvc_plant_node', 'tvc_controller_node',
            'tvc_autopilot_node', 'tvc_bringup', 'tvc_campaign'} <= set(PACKAGES)
    assert len(MODULES) > 30


def test_no_import_cycle_inside_the_packages():
    state, stack = {}, []

    def visit(node):
        state[node] = 'open'
        stack.append(node)
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 'open':
                cycle = stack[stack.index(nxt):] + [nxt]
                pytest.fail('import cycle: ' + ' -> '.join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 'done'
    for name in sorted(GRAPH):
        if name not in state:
            visit(name)


@pytest.mark.parametrize('name', sorted(n for n in MODULES if n.split('.')[0] in ROS_FREE))
def test_the_core_and_the_campaigns_never_import_ros(name):
    ros = sorted(set(external_imports(MODULES[name])) & set(ROS))
    assert not ros, f'{name} imports {ros}'


def test_packages_import_only_the_layers_below_them():
    for name, deps in GRAPH.items():
        pkg = name.split('.')[0]
        mine = LAYER.get(pkg, 2)
        for dep in deps:
            other = dep.split('.')[0]
            if other != pkg:
                assert LAYER.get(other, 2) < mine, f'{name} imports {dep}'


def test_topic_names_come_only_from_the_interface_module():
    """Every topic name of the contract is written once, in tvc_core/interface.py: any other
    module takes it from there (its absolute name, or ``relative()`` of it), never a literal."""
    from tvc_core.interface import NAMESPACE, relative, TOPICS
    names = {t.name for t in TOPICS} | {relative(t.name) for t in TOPICS
                                        if t.name.startswith(NAMESPACE + '/')}
    found = []
    for name, path in MODULES.items():
        if name == 'tvc_core.interface':
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Constant) and node.value in names:
                found.append(f'{path.relative_to(ROOT)}:{node.lineno} {node.value!r}')
    assert not found, 'topic names written outside tvc_core/interface.py:\n' + '\n'.join(found)
