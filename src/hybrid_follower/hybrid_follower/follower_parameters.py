"""The follower controller's ROS parameters: declaration with descriptors, start-up and runtime validation.

The parameters themselves are documented in :mod:`hybrid_follower.follower_node`. Everything is
read-only except the law's gains, S_f and ``max_contact_force``; a bad value at start-up raises
:class:`hybrid_common.parameters.ParameterError` naming the parameter, a bad runtime set is rejected
as a whole with the reason.
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from hybrid_common.graph import ACCELERATION_SOURCES, CLOCK_MODES
from hybrid_common.parameters import ParameterError, declare, reject_unknown_parameters, require
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from hybrid_follower.hybrid import HybridConfig, HybridGains
from hybrid_follower.safety import SafetyParams, check_safety_parameter, safety_params_from

GAIN_NAMES = ('K_pp', 'K_pd', 'K_fp', 'K_fd')
"""The law's gain diagonals (4.31, 4.32), changeable at run time."""
RUNTIME_SAFETY = ('max_contact_force',)
"""The safety parameters changeable at run time (every other one is read-only)."""
SAFETY_DESCRIPTIONS = {
    'leader_stale_periods': 'Leader data older than this many control periods is stale: hold',
    'wrench_stale_periods': 'Wrench older than this many control periods is stale: force axes fall back',
    'state_stale_periods': 'Realtime: own state older than this many periods is reported (no command)',
    'max_lead_periods': "A stamp more than this many periods ahead of the current step is dropped ('stamp_future')",
    'min_singular_value': 'Kinematic guard: sigma_min(J) below this raises the Jacobian damping to its square',
    'euler_guard_cos': 'Euler guard: |cos theta| below this holds (leader) or joint-holds (follower)',
    'max_contact_force': 'Back off when the measured |F| exceeds this [N]; changeable at run time',
    'force_release_ratio': 'Back-off ends when |F| < ratio * max_contact_force',
    'hold_stiffness': 'Joint hold stiffness k_p [1/s^2] (mass-scaled)',
    'hold_damping': 'Joint hold damping k_d [1/s] (mass-scaled)',
}


@dataclass(frozen=True)
class FollowerParameters:
    """The follower node's read-only parameters, validated (namespaces absolute, joint names expanded)."""

    scenario_file: str
    follower_namespace: str  # '/follower'
    leader_namespace: str  # '/leader'
    follower_joint_prefix: str  # joint names: arm_sim.robot_config.graph_joint_names(robot, prefix, namespace)
    leader_joint_prefix: str
    leader_acceleration: str  # one of ACCELERATION_SOURCES
    clock_mode: str  # one of CLOCK_MODES
    world_frame: str
    safety: SafetyParams

    @property
    def measured_acceleration(self) -> bool:
        return self.leader_acceleration == 'measured'

    @property
    def realtime(self) -> bool:
        return self.clock_mode == 'realtime'


def _as_list(value: Any) -> list[Any]:
    return list(value) if isinstance(value, (list, tuple, array.array)) else [value]


def check_selection(value: Any) -> str | None:
    """None if ``value`` is a valid S_f diagonal, else the reason (naming the parameter)."""
    v = _as_list(value)
    if len(v) != 6 or any(isinstance(x, bool) or x not in (0, 1) for x in v):
        return f"parameter 'selection_force': expected 6 integers each 0 or 1, got {v}"
    return None


def check_gain(name: str, value: Any) -> str | None:
    """None if ``value`` is a valid gain diagonal, else the reason (naming the parameter)."""
    v = _as_list(value)
    if len(v) != 6 or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0 for x in v
    ):
        return f"parameter '{name}': expected 6 finite positive numbers, got {v}"
    return None


def check_runtime(params: list[Parameter]) -> str | None:
    """None if every runtime-changeable parameter in ``params`` is valid, else the first reason."""
    for p in params:
        if p.name == 'selection_force':
            reason = check_selection(p.value)
        elif p.name in GAIN_NAMES:
            reason = check_gain(p.name, p.value)
        elif p.name in RUNTIME_SAFETY:
            reason = check_safety_parameter(p.name, p.value)
        else:
            continue
        if reason:
            return reason
    return None


def on_set_parameters(params: list[Parameter]) -> SetParametersResult:
    """The node's set-parameters callback: accept all or reject all, with the reason."""
    reason = check_runtime(params)
    return SetParametersResult(successful=reason is None, reason=reason or '')


def declare_follower_parameters(node: Node) -> FollowerParameters:
    """Declare and validate the read-only parameters (the scenario is loaded after this)."""
    scenario_file = declare(node, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
    fns = declare(node, 'follower_namespace', 'follower', 'Namespace of the follower plant and sensor')
    lns = declare(node, 'leader_namespace', 'leader', 'Namespace of the leader plant')
    names = "<prefix>1..6 (thesis arm, '' = '<ns>_joint_') or <prefix><URDF joint name> ('' = '<ns>_')"
    fprefix = declare(node, 'follower_joint_prefix', '', f'Follower joint names {names}')
    lprefix = declare(node, 'leader_joint_prefix', '', f'Leader joint names {names}')
    acc_source = declare(
        node,
        'leader_acceleration',
        'measured',
        "'measured' (leader joint_state_full) or 'estimated' (finite difference; not bit-comparable with headless)",
    )
    clock_mode = declare(node, 'clock_mode', 'lockstep', "'lockstep' (exact stamp pairing) or 'realtime'")
    world_frame = declare(node, 'world_frame', 'world', 'frame_id accepted on target_wrench (or empty)')
    defaults = SafetyParams()
    safety_values = {
        name: declare(
            node,
            name,
            getattr(defaults, name),
            SAFETY_DESCRIPTIONS[name],
            read_only=name not in RUNTIME_SAFETY,
            dynamic_typing=True,
        )
        for name in SafetyParams.names()
    }
    require(
        acc_source in ACCELERATION_SOURCES,
        'leader_acceleration',
        f'expected one of {list(ACCELERATION_SOURCES)}, got {acc_source!r}',
    )
    require(clock_mode in CLOCK_MODES, 'clock_mode', f'expected one of {list(CLOCK_MODES)}, got {clock_mode!r}')
    require(bool(fns.strip('/')), 'follower_namespace', 'must not be empty')
    require(bool(lns.strip('/')), 'leader_namespace', 'must not be empty')
    for name, value in safety_values.items():
        reason = check_safety_parameter(name, value)
        if reason:
            raise ParameterError(reason)
    return FollowerParameters(
        scenario_file,
        '/' + fns.strip('/'),
        '/' + lns.strip('/'),
        fprefix,
        lprefix,
        acc_source,
        clock_mode,
        world_frame,
        safety_params_from(safety_values),
    )


def declare_control_parameters(node: Node, config: HybridConfig) -> None:
    """Declare S_f and the gains with the scenario's values as defaults, validate them, and refuse
    any parameter the node does not declare (call it after every other declaration)."""
    node.declare_parameter(
        'selection_force',
        [int(x) for x in config.selection_force],
        ParameterDescriptor(description='Diagonal of S_f (6 x 0|1, 1 = force-controlled axis); changeable at run time'),
    )
    for name in GAIN_NAMES:
        # dynamic_typing: integer lists (K_pp:=[400,400,400,100,100,100]) are accepted as well as doubles.
        node.declare_parameter(
            name,
            [float(x) for x in getattr(config.gains, name)],
            ParameterDescriptor(
                description=f'Gain {name} (6 positive numbers, task axes x y z phi theta psi); changeable at run time',
                dynamic_typing=True,
            ),
        )
    reason = check_runtime(node.get_parameters(['selection_force', *GAIN_NAMES]))
    if reason:
        raise ParameterError(reason)
    reject_unknown_parameters(node)


def config_from_parameters(node: Node, base: HybridConfig) -> HybridConfig:
    """``base`` with the node's current S_f and gains."""
    selection = np.array(node.get_parameter('selection_force').value, dtype=float)
    gains = HybridGains(*(np.array(node.get_parameter(n).value, dtype=float) for n in GAIN_NAMES))
    return replace(base, gains=gains, selection_force=selection)


def safety_update(params: list[Parameter]) -> dict[str, Any]:
    """The runtime safety parameters in a (validated) set, as the values :class:`SafetyParams` holds."""
    return {p.name: float(p.value) for p in params if p.name in RUNTIME_SAFETY}
