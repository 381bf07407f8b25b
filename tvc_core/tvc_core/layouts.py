"""Plot layouts for the suite's topics: Foxglove (live over ``tvc view`` or a bag) and
PlotJuggler (bags), generated from the interface contract so the indices stay right.

Per channel: the reference the controller followed against the nozzle angle (transducer and,
in simulation, the true angle), the tracking error, the torque (commanded and applied), the
friction estimate against the simulated friction; and the diagnostics of each channel's
controller and plant. ``python -m tvc_core.layouts`` writes ``docs/foxglove/tvc.json`` and
``docs/plotjuggler/tvc.xml``; a test checks they are current.

Foxglove addresses array elements by index (``position[3]``), PlotJuggler JointState values
by name (``/topic/<name>/position``); both come from :mod:`tvc_core.interface`.
"""

from __future__ import annotations

import json
from pathlib import Path
from xml.dom import minidom
import xml.etree.ElementTree as ET

from .interface import (controller_state_names, DIAGNOSTICS_TOPIC, motor_joint, nozzle_joint,
                        SIM_LOAD_NAMES)
from .interface import CONTROLLER_STATE_TOPIC as STATE, NOZZLE_STATES_TOPIC as NOZZLE
from .interface import SIM_LOADS_TOPIC as LOADS, SIM_STATES_TOPIC as TRUTH
from .interface import TORQUE_COMMAND_TOPIC as COMMAND
from .params import CHANNEL_NAMES

__all__ = ['foxglove_layout', 'plotjuggler_layout', 'plot_series', 'write_layouts']

COLORS = ('#1f77b4', '#d62728', '#2ca02c', '#ff7f0e')


def _truth_joints() -> list[str]:
    """The joints of /tvc/sim/joint_states in the plant's order."""
    return [j for c in CHANNEL_NAMES for j in (motor_joint(c), nozzle_joint(c))]


def plot_series(channel: str) -> list[tuple[str, str, list[tuple[str, str, int, str]]]]:
    """The plots of a channel: (title, unit, [(label, topic, field, index, JointState name)]).

    ``field`` is the JointState array, ``index`` the element in it, ``name`` the joint or
    named value at that index.
    """
    ch = CHANNEL_NAMES.index(channel)
    state = controller_state_names()
    loads = list(SIM_LOAD_NAMES)
    truth = _truth_joints()

    def named(label, topic, names, name, field='position'):
        return (label, topic, field, names.index(name), name)
    return [
        (f'{channel}: reference and nozzle angle', 'rad', [
            named('reference', STATE, state, f'{channel}/reference_rad'),
            ('nozzle (transducer)', NOZZLE, 'position', ch, nozzle_joint(channel)),
            named('nozzle (true, sim)', TRUTH, truth, nozzle_joint(channel))]),
        (f'{channel}: tracking error', 'rad', [
            named('reference - nozzle estimate', STATE, state, f'{channel}/error_rad')]),
        (f'{channel}: motor torque', 'N m', [
            ('commanded', COMMAND, 'effort', ch, motor_joint(channel)),
            named('applied (sim)', LOADS, loads, f'{channel}/applied_torque_nm')]),
        (f'{channel}: friction', 'N m', [
            named('estimate', STATE, state, f'{channel}/friction_estimate_nm'),
            named('true (sim)', LOADS, loads, f'{channel}/friction_nm')]),
    ]


def _split(panels: list, direction: str):
    """A Foxglove mosaic of ``panels`` in equal parts along ``direction``."""
    if len(panels) == 1:
        return panels[0]
    half = len(panels) // 2
    return {'first': _split(panels[:half], direction),
            'second': _split(panels[half:], direction),
            'direction': direction, 'splitPercentage': 100.0 * half / len(panels)}


def foxglove_layout() -> dict:
    """The Foxglove layout (Import layout in the app; ``docs/foxglove/tvc.json``)."""
    config: dict[str, dict] = {}
    columns = []
    for channel in CHANNEL_NAMES:
        ids = []
        for k, (title, unit, series) in enumerate(plot_series(channel)):
            panel = f'Plot!{channel}{k}'
            config[panel] = {
                'title': f'{title} [{unit}]',
                'paths': [{'value': f'{topic}.{field}[{index}]', 'enabled': True,
                           'timestampMethod': 'receiveTime', 'label': label,
                           'color': COLORS[i]}
                          for i, (label, topic, field, index, _) in enumerate(series)],
                'showXAxisLabels': True, 'showYAxisLabels': True, 'showLegend': True,
                'legendDisplay': 'floating', 'showPlotValuesInLegend': True,
                'isSynced': True, 'xAxisVal': 'timestamp', 'sidebarDimension': 240,
            }
            ids.append(panel)
        columns.append(_split(ids, 'column'))
    diagnostics = ['DiagnosticSummary!tvc']
    config['DiagnosticSummary!tvc'] = {'minLevel': 0, 'pinnedIds': [], 'hardwareIdFilter': '',
                                       'topicToRender': DIAGNOSTICS_TOPIC, 'sortByLevel': True}
    for channel in CHANNEL_NAMES:
        for node in ('tvc_controller', 'tvc_plant'):
            panel = f'DiagnosticStatusPanel!{node}_{channel}'
            config[panel] = {'topicToRender': DIAGNOSTICS_TOPIC,
                             'selectedHardwareId': f'/{node}/{channel}',
                             'selectedName': f'{node}: {channel}', 'splitFraction': 0.5,
                             'numericPrecision': 4}
            diagnostics.append(panel)
    columns.append(_split(diagnostics, 'column'))
    return {'configById': config, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1}, 'layout': _split(columns, 'row')}


def plotjuggler_layout() -> str:
    """The PlotJuggler layout (``docs/plotjuggler/tvc.xml``): one tab per channel; JointState
    values by name as PlotJuggler's ROS 2 parser names them (``/topic/<name>/<field>``)."""
    root = ET.Element('root')
    tabs = ET.SubElement(root, 'tabbed_widget', name='Main Window', parent='main_window')
    for channel in CHANNEL_NAMES:
        plots = plot_series(channel)
        tab = ET.SubElement(tabs, 'Tab', containers='1', tab_name=channel)
        splitter = ET.SubElement(ET.SubElement(tab, 'Container'), 'DockSplitter',
                                 orientation='-', count=str(len(plots)),
                                 sizes=';'.join([f'{1 / len(plots):g}'] * len(plots)))
        for title, unit, series in plots:
            area = ET.SubElement(splitter, 'DockArea', name=f'{title} [{unit}]')
            plot = ET.SubElement(area, 'plot', style='Lines', mode='TimeSeries',
                                 flip_x='false', flip_y='false')
            ET.SubElement(plot, 'range', bottom='0', top='1', left='0', right='1')
            ET.SubElement(plot, 'limitY')
            for i, (_, topic, field, _, name) in enumerate(series):
                ET.SubElement(plot, 'curve', name=f'{topic}/{name}/{field}', color=COLORS[i])
    ET.SubElement(tabs, 'currentTabIndex', index='0')
    ET.SubElement(root, 'use_relative_time_offset', enabled='1')
    for tag in ('previouslyLoaded_Datafiles', 'customMathEquations', 'snippets'):
        ET.SubElement(root, tag)
    text = minidom.parseString(ET.tostring(root, encoding='unicode')).toprettyxml(indent=' ')
    return text


def write_layouts(docs: str | Path) -> list[Path]:
    """Write both layouts under ``docs`` (``foxglove/tvc.json``, ``plotjuggler/tvc.xml``)."""
    docs = Path(docs)
    out = [docs / 'foxglove' / 'tvc.json', docs / 'plotjuggler' / 'tvc.xml']
    for path, text in zip(out, (json.dumps(foxglove_layout(), indent=2) + '\n',
                                plotjuggler_layout())):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding='utf-8')
    return out


if __name__ == '__main__':
    for written in write_layouts(Path(__file__).resolve().parents[2] / 'docs'):
        print(f'wrote {written}')
