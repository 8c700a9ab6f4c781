"""Parameter declaration and start-up validation shared by the nodes (a bad value names the parameter)."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from hybrid_common.graph import CLOCK_MODES


class ParameterError(ValueError):
    """A node parameter is invalid at start-up; the message starts with the parameter's name."""


def declare(
    node: Node, name: str, default: Any, description: str, read_only: bool = True, dynamic_typing: bool = False
) -> Any:
    """Declare one parameter with a description and return its value (override or default).

    ``dynamic_typing``: accept any type (e.g. an integer for a double) and leave the check to the
    node's own validation, which names the expected form.
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic_typing)
    return node.declare_parameter(name, default, descriptor).value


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
