"""ROS 2 parameters generated from tvc_core's parameter dataclasses.

Every field of a tvc_core parameter dataclass becomes a ROS parameter ``<prefix><section>.<field>``
with a descriptor that carries the unit and description and, for numbers, the range, so rclpy
itself refuses a value of the wrong type or out of range, at start-up (from the YAML file) and
on every later set. The on-set hook then runs tvc_core's own validation (open bounds, choices,
rules spanning several parameters), so a node and ``tvc sim`` accept exactly the same values,
with the same messages.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from tvc_core.params import (ChannelConfig, CHANNEL_NAMES, check_value, describe, from_mapping,
                             ParameterError, PLANT_SECTIONS, plant_only_fields, range_text)
from tvc_core.timing import epoch_change_problem

__all__ = ['ParameterSet', 'declare', 'descriptor', 'install_parameter_hooks', 'NODE_SECTIONS',
           'excluded_fields', 'install_epoch_hook',
           'channel_parameter_sets']

# Per node: the ChannelConfig sections it declares for each channel (``<channel>.<section>.``),
# and the dotted prefixes of those it lets change while it runs. ``tvc hil`` and ``tvc params``
# write the parameter files from the same table.
NODE_SECTIONS = {
    'tvc_plant': (PLANT_SECTIONS, ('disturbance.',)),
    'tvc_controller': (('actuator', 'sensors', 'smc', 'pid', 'supervisor', 'reference'),
                       ('smc.k', 'smc.eta', 'smc.lambda', 'smc.k_prime', 'smc.adaptation_band',
                        'smc.switching_gain', 'pid.', 'supervisor.')),
    'tvc_autopilot': (('reference', 'actuator'), ('reference.',)),
}

_TYPES = {'float': ParameterType.PARAMETER_DOUBLE, 'int': ParameterType.PARAMETER_INTEGER,
          'str': ParameterType.PARAMETER_STRING, 'bool': ParameterType.PARAMETER_BOOL}


def descriptor(name: str, f: dataclasses.Field, read_only: bool) -> ParameterDescriptor:
    """The ParameterDescriptor of dataclass field ``f`` (description with units and range)."""
    meta = f.metadata
    unit = meta.get('unit') or ''
    # the annotation as written ('float' under postponed evaluation) or the type itself
    type_name = f.type if isinstance(f.type, str) else f.type.__name__
    d = ParameterDescriptor(
        name=name, type=_TYPES[type_name],
        description=f"{meta['description']}" + (f' [{unit}]' if unit and unit != '1' else ''),
        additional_constraints='allowed ' + range_text(meta),
        read_only=read_only or bool(meta.get('read_only')))
    low, high = meta.get('low'), meta.get('high')
    if meta.get('choices') is None and low is not None and high is not None:
        if type_name == 'float':
            d.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                         to_value=float(high), step=0.0)]
        elif type_name == 'int':
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    return d


def declare(node: Node, name: str, default: Any, text: str, *, read_only: bool = True,
            low: float | None = None, high: float | None = None,
            choices: tuple | None = None) -> Any:
    """Declare one of a node's own parameters (rate, mode, files) with a descriptor that
    carries its description, range or choices; return its value, refused by name when bad."""
    d = ParameterDescriptor(description=text, read_only=read_only)
    if choices is not None:
        d.additional_constraints = 'one of ' + ', '.join(repr(c) for c in choices)
    elif low is not None and high is not None:
        d.additional_constraints = f'[{low:g}, {high:g}]'
        if isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                         to_value=float(high), step=0.0)]
        elif isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    _integer_override_as_float(node, name, default)
    value = node.declare_parameter(name, default, d).value
    if choices is not None and value not in choices:
        raise ParameterError(f'{name} = {value!r}: not allowed; allowed '
                             f'{d.additional_constraints}')
    return value


class ParameterSet:
    """A tvc_core parameter dataclass exposed as ROS parameters of ``node``.

    Parameters
    ----------
    node : Node
        The node that declares the parameters.
    cls : type
        The dataclass (e.g. ``ChannelConfig``).
    prefix : str
        Prefix of every parameter name, e.g. ``'pitch.'``.
    base : object
        Defaults (an instance of ``cls``), e.g. a scenario's configuration.
    sections : tuple of str, optional
        Only these top-level fields of ``cls`` become parameters; the others keep ``base``.
    tunable : tuple of str, optional
        Dotted name prefixes that may change while the node runs; all others are read-only.
    exclude : tuple of str, optional
        Dotted names within those sections that do not become parameters (they keep ``base``).
    """

    def __init__(self, node: Node, cls: type, prefix: str, base: Any,
                 sections: tuple[str, ...] | None = None, tunable: tuple[str, ...] = (),
                 exclude: tuple[str, ...] = ()) -> None:
        self.node, self.cls, self.prefix, self.base = node, cls, prefix, base
        self.fields = {}
        for name, f in describe(cls):
            if (sections is not None and name.split('.')[0] not in sections) \
                    or name in exclude:
                continue
            full = prefix + name
            self.fields[full] = (name, f)
            value = _get(base, name)
            ro = not any(name.startswith(t) for t in tunable)
            _integer_override_as_float(node, full, value)
            node.declare_parameter(full, value, descriptor(full, f, ro))
        self.value = self._build({})

    def _build(self, changes: dict[str, Any]) -> Any:
        nested: dict[str, Any] = {}
        for full, (name, f) in self.fields.items():
            value = changes[full] if full in changes else \
                self.node.get_parameter(full).value
            node = nested
            parts = name.split('.')
            for p in parts[:-1]:
                node = node.setdefault(p, {})
            node[parts[-1]] = value
        return from_mapping(self.cls, nested, self.prefix, self.base)

    def validate(self, params) -> tuple[Any | None, str]:
        """(new value, '') if the parameters are acceptable, else (None, reason)."""
        changes = {}
        for p in params:
            if p.name not in self.fields:
                continue
            name, f = self.fields[p.name]
            try:
                changes[p.name] = check_value(p.name, p.value, f)
            except ParameterError as exc:
                return None, str(exc)
        if not changes:
            return self.value, ''
        try:
            return self._build(changes), ''
        except ParameterError as exc:
            return None, str(exc)

    def owns(self, params) -> bool:
        return any(p.name in self.fields for p in params)


def channel_parameter_sets(node: Node, node_name: str,
                           base: dict[str, ChannelConfig]) -> list['ParameterSet']:
    """One ParameterSet per channel of :data:`NODE_SECTIONS`[``node_name``], on ``base``."""
    sections, tunable = NODE_SECTIONS[node_name]
    return [ParameterSet(node, ChannelConfig, f'{ch}.', base[ch], sections=sections,
                         tunable=tunable, exclude=excluded_fields(node_name))
            for ch in CHANNEL_NAMES]


def excluded_fields(node_name: str) -> tuple[str, ...]:
    """The fields of its sections a node does not declare: the rig's own errors, except for
    the plant (:func:`tvc_core.params.plant_only_fields`)."""
    return () if node_name == 'tvc_plant' else plant_only_fields()


def install_parameter_hooks(node: Node, sets: list[ParameterSet],
                            apply: Callable[[], None]) -> None:
    """Validate every set against all ``sets``; on success update them and call ``apply``."""
    pending: dict[int, Any] = {}

    def on_set(params) -> SetParametersResult:
        pending.clear()                   # nothing of an earlier, refused set survives
        for i, ps in enumerate(sets):
            if not ps.owns(params):
                continue
            value, reason = ps.validate(params)
            if value is None:
                pending.clear()
                node.get_logger().warning(f'parameter change refused: {reason}')
                return SetParametersResult(successful=False, reason=reason)
            pending[i] = value
        return SetParametersResult(successful=True)

    def post_set(params) -> None:
        if not pending:
            return
        for i, value in pending.items():
            sets[i].value = value
        pending.clear()
        apply()

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


def install_epoch_hook(node: Node, get: Callable[[], int], put: Callable[[int], None],
                       period_ns: int, problem: Callable[[int, int, int, int], str] =
                       epoch_change_problem) -> None:
    """Let the node's ``epoch_ns`` (scenario time 0 on the wall clock, realtime) be postponed
    while it runs, by whole periods of its loop and only before the scenario begins: what
    ``tvc hil`` does when the controller arms late. Any other change is refused with the
    reason (``problem(old, new, now, period)``, by default
    :func:`tvc_core.timing.epoch_change_problem`)."""
    def on_set(params) -> SetParametersResult:
        for p in params:
            if p.name == 'epoch_ns':
                why = problem(get(), int(p.value), time.time_ns(), period_ns)
                if why:
                    node.get_logger().warning(f'parameter change refused: {why}')
                    return SetParametersResult(successful=False, reason=why)
        return SetParametersResult(successful=True)

    def post_set(params) -> None:
        for p in params:
            if p.name == 'epoch_ns' and int(p.value) != get():
                before = get()
                put(int(p.value))
                node.get_logger().info(f'scenario time 0 postponed by '
                                       f'{(int(p.value) - before) * 1e-9:.3f} s')

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)
    node.scenario_epoch = get        # said on /diagnostics, so a bag shows who kept which


def _integer_override_as_float(node: Node, name: str, default: Any) -> None:
    """Take an integer given for a floating-point parameter (``-p duration_s:=20``, a launch
    argument ``duration_s:=20``) as that number, as the YAML of a parameter file would be read
    by a person; rclpy would refuse it as the wrong type. rclpy has no public access to the
    overrides, hence the private dictionary."""
    overrides = getattr(node, '_parameter_overrides', {})
    given = overrides.get(name)
    if isinstance(default, float) and given is not None \
            and given.type_ == Parameter.Type.INTEGER:
        overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))


def _get(obj: Any, dotted: str) -> Any:
    for part in dotted.split('.'):
        obj = getattr(obj, part)
    return obj
