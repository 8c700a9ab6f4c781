"""The table of every node's parameters, generated from the declarations (``docs/parameters.md``).

Each node of the graph is constructed in-process, in a context of its own, with only what it needs to
start (a scenario; the managed controllers with ``autostart`` false, so nothing is loaded) and its
declarations are read back: name, type, declared default, range, read-only flag, description and
additional constraints, exactly as ``ros2 param describe`` shows them. rclpy's own parameters
(:data:`RCLPY_PARAMETERS`, on every node) are left out. ``scripts/param_table.py`` writes the table;
a test checks that the committed one is current.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hybrid_common.parameters import INT64_MAX, declared_defaults
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

SCENARIO = 'circle_step'
"""The scenario the nodes that load one at construction are started with (it sets no default)."""

TYPE_NAMES = {
    ParameterType.PARAMETER_BOOL: 'bool',
    ParameterType.PARAMETER_INTEGER: 'integer',
    ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_BOOL_ARRAY: 'bool[]',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer[]',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double[]',
    ParameterType.PARAMETER_STRING_ARRAY: 'string[]',
}
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')
"""The parameters rclpy declares on every node (not listed)."""
KIND_NAMES = {'double': 'double', 'double_array': 'double[]', 'integer_array': 'integer[]'}


@dataclass(frozen=True)
class NodeEntry:
    """One node of the table: the heading, how it is run, and how to construct it for the table."""

    title: str
    executable: str
    factory: Callable[..., Node]


def _scenario(**extra: Any) -> list[Parameter]:
    return [Parameter('scenario_file', value=SCENARIO), *(Parameter(k, value=v) for k, v in extra.items())]


def _plant(**kw: Any) -> Node:
    from arm_sim.plant_node import PlantNode

    return PlantNode(namespace='leader', parameter_overrides=_scenario(), **kw)


def _sensor(**kw: Any) -> Node:
    from wall_sensor.sensor_node import WallSensorNode

    return WallSensorNode(namespace='follower', parameter_overrides=_scenario(), **kw)


def _leader(**kw: Any) -> Node:
    from hybrid_leader.leader_node import LeaderNode

    return LeaderNode(namespace='leader', parameter_overrides=_scenario(autostart=False), **kw)


def _follower(**kw: Any) -> Node:
    from hybrid_follower.follower_node import FollowerNode

    return FollowerNode(namespace='follower', parameter_overrides=_scenario(autostart=False), **kw)


def _clock(**kw: Any) -> Node:
    from arm_sim.clock_node import LockstepClock

    return LockstepClock(**kw)


def _markers(**kw: Any) -> Node:
    from hybrid_bringup.markers_node import MarkersNode

    return MarkersNode(parameter_overrides=_scenario(), **kw)


NODES: tuple[NodeEntry, ...] = (
    NodeEntry('Plant (`/<arm>/plant`)', 'python -m arm_sim.plant_node', _plant),
    NodeEntry('Wrist F/T sensor (`/<follower>/sensor`)', 'python -m wall_sensor.sensor_node', _sensor),
    NodeEntry('Leader controller (`/leader/controller`, managed)', 'python -m hybrid_leader.leader_node', _leader),
    NodeEntry(
        'Follower controller (`/<follower>/controller`, managed)',
        'python -m hybrid_follower.follower_node',
        _follower,
    ),
    NodeEntry('Coordinator (`/coordinator`)', 'python -m arm_sim.clock_node', _clock),
    NodeEntry('Markers (`/markers`)', 'python -m hybrid_bringup.markers_node', _markers),
)
"""Every node of the graph with parameters, in the order the table lists them (titles: the names in a graph
run, ``hybrid_bringup.graph_runner``)."""


def _value(value: Any) -> str:
    if value is None:
        return "unset: the scenario's"
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return f"`'{value}'`"
    if isinstance(value, float) and math.isinf(value):
        return 'inf'
    if isinstance(value, (list, tuple)):
        return '`[' + ', '.join(_value(v).strip('`') for v in value) + ']`'
    return f'`{value}`'


def _bound(value: float) -> str:
    if value == INT64_MAX:
        return 'INT64_MAX'
    return 'inf' if math.isinf(value) else str(value)


def _range(d: ParameterDescriptor) -> str:
    if d.integer_range:
        r = d.integer_range[0]
        return f'[{_bound(r.from_value)}, {_bound(r.to_value)}]' + (f' step {r.step}' if r.step > 1 else '')
    if d.floating_point_range:
        r = d.floating_point_range[0]
        return f'[{_bound(r.from_value)}, {_bound(r.to_value)}]' + (f' step {r.step}' if r.step else '')
    return ''


def _type(node: Node, name: str, d: ParameterDescriptor) -> str:
    coercion = node.__dict__.get('_parameter_coercion')
    kind = coercion.kinds.get(name) if coercion is not None else None
    if kind is not None:
        return KIND_NAMES[kind]
    return TYPE_NAMES.get(d.type, 'any')


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def node_rows(node: Node) -> list[str]:
    """The table rows of one node's parameters (declaration order, rclpy's own left out)."""
    defaults = declared_defaults(node)
    rows = []
    for name in node._parameters:  # rclpy keeps the declaration order here (no public accessor)
        if name in RCLPY_PARAMETERS:
            continue
        d = node.describe_parameter(name)
        default = defaults[name] if name in defaults else node.get_parameter(name).value
        text = d.description + (f' ({d.additional_constraints})' if d.additional_constraints else '')
        cells = [f'`{name}`', _type(node, name, d), _value(default), _range(d), 'no' if d.read_only else 'yes']
        rows.append('| ' + ' | '.join([*map(_cell, cells), _cell(text)]) + ' |')
    return rows


HEADER = """# Parameters of every node

Generated by `scripts/param_table.py` from the nodes' declarations (do not edit; a test checks that this
file is current). What `ros2 param describe <node> <name>` shows: type, default, range, whether it can
be set at run time, description and constraints.

- A range includes both ends (the ROS rule); where a parameter excludes an end (`> 0`, `< 1`) or
  infinity, the node's own check rejects it with a reason naming the parameter.
- An array parameter cannot carry a ROS range: its constraint is in the description and the node checks
  each entry.
- `double` parameters accept integers (`K_fp:=[10,10,10,1,1,1]`, `max_contact_force:=40`); they stay
  doubles.
- Read-only parameters are set at start-up (`-p name:=value`, `--params-file`); an unknown or invalid one
  makes the node refuse to start, naming it. rclpy's own `use_sim_time` and `start_type_description_service`
  (every node) are not listed.
"""

COLUMNS = '| parameter | type | default | range | run time | description |\n|---|---|---|---|---|---|'


def render() -> str:
    """The whole table (Markdown), every node of :data:`NODES` constructed and destroyed in turn."""
    import rclpy

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    parts = [HEADER]
    for entry in NODES:
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = entry.factory(context=context)
            try:
                parts.append(f'## {entry.title}\n\n`{entry.executable}`\n\n{COLUMNS}\n' + '\n'.join(node_rows(node)))
            finally:
                node.destroy_node()
        finally:
            context.try_shutdown()
    return '\n\n'.join(parts) + '\n'
