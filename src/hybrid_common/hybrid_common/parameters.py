"""Parameter declaration and validation shared by the nodes (a bad value names the parameter).

What a ROS user meets (``ros2 param describe / set``):

* Every parameter has a description; a numeric one with a bound carries it as an ``IntegerRange``
  or ``FloatingPointRange`` (:func:`declare` ``value_range``), which rclpy enforces on every set and
  ``ros2 param describe`` shows. An array cannot carry a range (the ROS descriptor's ranges apply to
  scalars only): its constraint is in ``additional_constraints`` and enforced by the node's own check.
* Integers stand for doubles without changing the parameter's type (``K_fp:=[10,10,10,1,1,1]``,
  ``max_contact_force:=40``): :func:`declare` ``kind`` converts an integer override before the
  declaration, and :class:`ParameterCoercion`, the node's pre-set callback (rclpy calls it for
  ``set_parameters``, ``set_parameters_atomically`` and the ``~/set_parameters*`` services, before any
  check), converts later sets. A double array stays a double array.
* A start-up value that fails its check or range raises :class:`ParameterError` naming the parameter
  (before rclpy's own check, whose message does not always name it); the node refuses to start.

:func:`declared_defaults` keeps each parameter's declared default (what the generated parameter table,
``scripts/param_table.py``, lists).
"""

from __future__ import annotations

import array
import math
import weakref
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from hybrid_common.graph import CLOCK_MODES

INT64_MAX = 2**63 - 1
"""The largest ROS integer parameter value: the upper end of an ``IntegerRange`` that has no other bound."""
NO_UPPER_BOUND = math.inf
"""The upper end of a ``FloatingPointRange`` that has none (rclpy and ``ros2 param describe`` take ``inf``;
an infinite value itself sits on that edge, so the node's own check rejects it as not finite)."""

KINDS = ('double', 'double_array', 'integer_array')
"""The parameter kinds :class:`ParameterCoercion` keeps: integers become doubles for the first two,
integral doubles become integers for the last."""

Check = Callable[[Any], 'str | None']
"""A value check: None if valid, else the reason (naming the parameter)."""


class ParameterError(ValueError):
    """A node parameter is invalid at start-up; the message starts with the parameter's name."""


_DEFAULTS: weakref.WeakKeyDictionary[Node, dict[str, Any]] = weakref.WeakKeyDictionary()


def coerce(value: Any, kind: str) -> Any:
    """``value`` in the form of ``kind`` (:data:`KINDS`) where that is exact, else unchanged (the check
    then names what is wrong): int -> float, [int] -> [float], [integral float] -> [int]."""
    if kind not in KINDS:
        raise ValueError(f'kind: expected one of {list(KINDS)}, got {kind!r}')
    if kind == 'double':
        return float(value) if isinstance(value, int) and not isinstance(value, bool) else value
    if not isinstance(value, (list, tuple, array.array)):
        return value
    items = list(value)
    if any(isinstance(x, bool) for x in items):
        return value
    if kind == 'double_array' and all(isinstance(x, (int, float)) for x in items):
        return [float(x) for x in items]
    if kind == 'integer_array' and all(isinstance(x, int) or (isinstance(x, float) and x.is_integer()) for x in items):
        return [int(x) for x in items]
    return value


class ParameterCoercion:
    """A node's pre-set parameters callback: values of the registered parameters in their kind's form.

    rclpy concatenates what every pre-set callback returns, so a node registers exactly one:
    ``ParameterCoercion(node)`` adds itself; :func:`declare` with ``kind`` registers the parameter.
    """

    def __init__(self, node: Node) -> None:
        self.kinds: dict[str, str] = {}
        node.add_pre_set_parameters_callback(self)
        node.__dict__['_parameter_coercion'] = self  # found by declare()

    def __call__(self, params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            kind = self.kinds.get(p.name)
            if kind is not None and p.type_ != Parameter.Type.NOT_SET:
                value = coerce(p.value, kind)
                p = p if value is p.value else Parameter(p.name, value=value)
            out.append(p)
        return out


def _range_descriptor(default: Any, kind: str | None, value_range: tuple[float, float]) -> dict[str, Any]:
    low, high = value_range
    if kind == 'double' or isinstance(default, float):
        return {'floating_point_range': [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]}
    return {'integer_range': [IntegerRange(from_value=int(low), to_value=int(high), step=1)]}


def _in_range(value: Any, value_range: tuple[float, float]) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return True  # a type error: rclpy's type check (or the node's own) names it
    return value_range[0] <= value <= value_range[1]


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    read_only: bool = True,
    dynamic_typing: bool = False,
    *,
    value_range: tuple[float, float] | None = None,
    constraints: str = '',
    kind: str | None = None,
    check: Check | None = None,
) -> Any:
    """Declare one parameter with a descriptor and return its value (override or default).

    ``value_range`` (low, high): an ``IntegerRange`` (integer default) or ``FloatingPointRange``
    (double default or ``kind`` 'double'), both ends included (rclpy's rule). ``constraints``: the
    descriptor's ``additional_constraints`` text. ``kind`` (:data:`KINDS`): integers stand for doubles
    (or integral doubles for integers) without changing the type, at start-up and, with the node's
    :class:`ParameterCoercion`, on later sets. ``check``: the node's own validation, run on the start-up
    value before the declaration (a failure raises :class:`ParameterError` with its reason).
    ``dynamic_typing``: leave a wrong type to the node's on-set check, which names the parameter and
    the expected form (rclpy's static check does not name it); with ``kind`` the stored type still
    never changes. ``default`` None (with ``dynamic_typing``) declares the parameter unset.
    """
    overrides = getattr(node, '_parameter_overrides', {})  # rclpy keeps the overrides here (no public accessor)
    if kind is not None:
        coercion = node.__dict__.get('_parameter_coercion')
        if coercion is None:
            raise ValueError(f'parameter {name!r}: kind {kind!r} needs the node to have a ParameterCoercion')
        coercion.kinds[name] = kind
        if name in overrides:
            overrides[name] = Parameter(name, value=coerce(overrides[name].value, kind))
    value = overrides[name].value if name in overrides else default
    if check is not None and value is not None:
        reason = check(value)
        if reason:
            raise ParameterError(reason)
    if value_range is not None and not _in_range(value, value_range):
        low, high = value_range
        raise ParameterError(f"parameter '{name}': expected a value in [{low}, {high}], got {value!r}")
    fields = _range_descriptor(default, kind, value_range) if value_range is not None else {}
    descriptor = ParameterDescriptor(
        description=description,
        read_only=read_only,
        dynamic_typing=dynamic_typing,
        additional_constraints=constraints,
        **fields,
    )
    _DEFAULTS.setdefault(node, {})[name] = default
    return node.declare_parameter(name, default, descriptor).value


def declared_defaults(node: Node) -> dict[str, Any]:
    """The defaults of the parameters ``node`` declared through :func:`declare`, by name (declaration order)."""
    return dict(_DEFAULTS.get(node, {}))


def require(condition: bool, name: str, message: str) -> None:
    """Start-up validation: raise :class:`ParameterError` naming the parameter."""
    if not condition:
        raise ParameterError(f"parameter '{name}': {message}")


def reject_unknown_parameters(node: Node) -> None:
    """Refuse to start on a parameter override (``-p``, ``--params-file``, ``parameter_overrides``)
    that this node does not declare: a typo must not be silently ignored.

    Call it after every ``declare``. Note that a ``/**`` (wildcard) section of a parameter file
    applies to every node, so it may only hold keys every node that reads the file declares.
    """
    declared = set(node._parameters)  # rclpy keeps declared parameters here (no public accessor)
    overrides = getattr(node, '_parameter_overrides', {})  # likewise for the overrides
    unknown = sorted(set(overrides) - declared)
    if unknown:
        raise ParameterError(
            f"parameter '{unknown[0]}': unknown to node {node.get_name()!r} "
            f'(it accepts {sorted(declared - {"use_sim_time"})})'
        )


def declare_graph_node(node: Node, default_namespace: str) -> tuple[str, str, str, str]:
    """The parameters every state-driven node shares: ``scenario_file``, ``clock_mode`` and
    ``joint_name_prefix``; validated (unknown parameters refused). Returns (scenario_file,
    clock_mode, joint_name_prefix, the arm's name: the last part of the namespace); the joint names
    follow from the robot (``arm_sim.robot_config.graph_joint_names``) once the scenario is loaded."""
    scenario_file = declare(node, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
    clock_mode = declare(
        node, 'clock_mode', 'lockstep', "'lockstep' or 'realtime' (realtime: act on the newest input only)"
    )
    prefix = declare(
        node,
        'joint_name_prefix',
        '',
        "Expected joint names: <prefix>1..6 for the thesis arm ('' = '<ns>_joint_'), "
        "<prefix><URDF joint name> for a URDF arm ('' = '<ns>_')",
    )
    require(clock_mode in CLOCK_MODES, 'clock_mode', f'expected one of {list(CLOCK_MODES)}, got {clock_mode!r}')
    reject_unknown_parameters(node)
    ns = node.get_namespace().strip('/').rsplit('/', 1)[-1] or default_namespace
    return scenario_file, clock_mode, prefix, ns


def one_line(text: object) -> str:
    """An error message on one line (YAML and rcl errors span several)."""
    return ' '.join(str(text).split())
