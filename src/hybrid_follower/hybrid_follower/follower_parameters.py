"""The follower controller's ROS parameters: declaration with descriptors, start-up and runtime validation.

The parameters themselves are documented in :mod:`hybrid_follower.follower_node` and listed with their
descriptors in ``docs/parameters.md`` (generated). All are declared when the node is constructed, so
``ros2 param`` works in every lifecycle state. Everything is read-only except the law's gains, S_f,
``max_contact_force`` and ``target_timeout_s``. A bounded number carries an ``IntegerRange`` /
``FloatingPointRange``; an array cannot carry one, so its constraint is in the descriptor's
``additional_constraints`` and checked here. Integers stand for doubles (``K_fp:=[10,10,10,1,1,1]``)
and stay doubles (:class:`hybrid_common.parameters.ParameterCoercion`).

The runtime-changeable parameters are declared with ``dynamic_typing`` so that a wrong type is
answered by :func:`check_runtime`, whose reason names the parameter and the expected form; the
coercion and that check together keep each one's type fixed. S_f and the gains are declared unset:
at configure they take the scenario's values unless a value was given (``-p``, or a set while
unconfigured), and keep their values across cleanup and configure, as ros2_control's controllers do.

A bad value at start-up raises :class:`hybrid_common.parameters.ParameterError` naming the parameter;
a bad runtime set is rejected as a whole with the reason.
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np
from hybrid_common.graph import ACCELERATION_SOURCES, CLOCK_MODES
from hybrid_common.parameters import (
    INT64_MAX,
    NO_UPPER_BOUND,
    ParameterCoercion,
    ParameterError,
    declare,
    reject_unknown_parameters,
    require,
)
from hybrid_common.ros2_control import DEFAULT_EFFORT_CONTROLLER, DEFAULT_FT_BROADCASTER, INTERFACE_PROFILES
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from wall_sensor.sensor import MAX_DELAY_STEPS
from wall_sensor.sensor_node import SCENARIO_DELAY

from hybrid_follower.hybrid import HybridConfig, HybridGains
from hybrid_follower.safety import SafetyParams, check_safety_parameter, safety_params_from
from hybrid_follower.safety_params import PARAMETER_RANGES

GAIN_NAMES = ('K_pp', 'K_pd', 'K_fp', 'K_fd')
"""The law's gain diagonals (4.31, 4.32), changeable at run time."""
CONTROL_NAMES = ('selection_force', *GAIN_NAMES)
"""S_f and the gains: unset until configure, then the scenario's unless given."""
RUNTIME_SAFETY = ('max_contact_force',)
"""The safety parameters changeable at run time (every other one is read-only)."""
TARGET_TIMEOUT = 'target_timeout_s'
DEFAULT_TARGET_TIMEOUT_S = 1.0
"""``target_timeout_s``: a target_wrench override not refreshed for this long [s] expires (0 = never)."""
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
    'resync_after_periods': 'A gap of more than this many periods (own steps, or leader held) resynchronizes',
    'resync_time_s': 'Resynchronization: blend from the last synchronized leader pose to the leader over this [s]',
}
ARRAY_NOTE = 'an array parameter cannot carry a ROS range: the node checks each entry'
"""What the descriptor of an array parameter says about its (missing) range."""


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
    interface_profile: str = 'native'  # or 'ros2_control' (hybrid_follower.ros2_control_topics)
    effort_controller: str = DEFAULT_EFFORT_CONTROLLER
    ft_broadcaster: str = DEFAULT_FT_BROADCASTER
    sensor_delay_steps: int = SCENARIO_DELAY  # the wrench's transport delay n [steps]; SCENARIO_DELAY: the scenario's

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


def check_target_timeout(value: Any) -> str | None:
    """None if ``value`` is a valid ``target_timeout_s``, else the reason."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        return f"parameter '{TARGET_TIMEOUT}': expected a finite number >= 0 [s] (0 = never expires), got {value!r}"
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
        elif p.name == TARGET_TIMEOUT:
            reason = check_target_timeout(p.value)
        else:
            continue
        if reason:
            return reason
    return None


def on_set_parameters(params: list[Parameter]) -> SetParametersResult:
    """The node's set-parameters callback: accept all or reject all, with the reason."""
    reason = check_runtime(params)
    return SetParametersResult(successful=reason is None, reason=reason or '')


def _ros_range(name: str) -> tuple[float, float]:
    low, high = PARAMETER_RANGES[name]
    if high is None:
        high = INT64_MAX if isinstance(low, int) else NO_UPPER_BOUND
    return low, high


def _declare_safety(node: Node) -> SafetyParams:
    defaults = SafetyParams()
    values = {}
    for name in SafetyParams.names():
        default = getattr(defaults, name)
        runtime = name in RUNTIME_SAFETY
        values[name] = declare(
            node,
            name,
            default,
            SAFETY_DESCRIPTIONS[name],
            read_only=not runtime,
            dynamic_typing=runtime,
            value_range=_ros_range(name),
            kind='double' if isinstance(default, float) else None,
            check=partial(check_safety_parameter, name),
        )
    return safety_params_from(values)


def _declare_control(node: Node) -> float:
    """S_f and the gains (unset until configure) and ``target_timeout_s``; returns the timeout."""
    declare(
        node,
        'selection_force',
        None,
        'Diagonal of S_f (1 = force-controlled axis, x y z phi theta psi); default: the scenario; '
        'changeable at run time',
        read_only=False,
        dynamic_typing=True,
        constraints=f'6 integers, each 0 or 1; {ARRAY_NOTE}',
        kind='integer_array',
        check=check_selection,
    )
    for name in GAIN_NAMES:
        declare(
            node,
            name,
            None,
            f'Gain {name} (4.31, 4.32), task axes x y z phi theta psi; default: the scenario; changeable at run time',
            read_only=False,
            dynamic_typing=True,
            constraints=f'6 finite numbers > 0 (integers are taken as doubles); {ARRAY_NOTE}',
            kind='double_array',
            check=partial(check_gain, name),
        )
    return declare(
        node,
        TARGET_TIMEOUT,
        DEFAULT_TARGET_TIMEOUT_S,
        'A target_wrench override expires this long [s] after its last message (0 = never); changeable at run time',
        read_only=False,
        dynamic_typing=True,
        value_range=(0.0, NO_UPPER_BOUND),
        constraints='a finite number >= 0',
        kind='double',
        check=check_target_timeout,
    )


def declare_follower_parameters(node: Node) -> tuple[FollowerParameters, float]:
    """Declare and validate every parameter, refuse unknown ones (``autostart`` is declared before, by
    :class:`hybrid_common.lifecycle.ManagedNode`), and register the runtime callbacks' coercion.
    Returns the read-only parameters and ``target_timeout_s``. The scenario is loaded at configure."""
    ParameterCoercion(node)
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
    safety = _declare_safety(node)
    target_timeout = _declare_control(node)
    require(
        acc_source in ACCELERATION_SOURCES,
        'leader_acceleration',
        f'expected one of {list(ACCELERATION_SOURCES)}, got {acc_source!r}',
    )
    require(clock_mode in CLOCK_MODES, 'clock_mode', f'expected one of {list(CLOCK_MODES)}, got {clock_mode!r}')
    require(bool(fns.strip('/')), 'follower_namespace', 'must not be empty')
    require(bool(lns.strip('/')), 'leader_namespace', 'must not be empty')
    profile = declare(
        node,
        'interface_profile',
        'native',
        "'native' (this project's topics) or 'ros2_control' (joint_states, <ft_broadcaster>/wrench, "
        "<effort_controller>/commands; realtime and leader_acceleration 'estimated' only)",
    )
    effort_controller = declare(
        node, 'effort_controller', DEFAULT_EFFORT_CONTROLLER, 'ros2_control: the JointGroupEffortController name'
    )
    ft_broadcaster = declare(
        node, 'ft_broadcaster', DEFAULT_FT_BROADCASTER, 'ros2_control: the force_torque_sensor_broadcaster name'
    )
    require(
        profile in INTERFACE_PROFILES,
        'interface_profile',
        f'expected one of {list(INTERFACE_PROFILES)}, got {profile!r}',
    )
    require(
        profile == 'native' or (clock_mode == 'realtime' and acc_source == 'estimated'),
        'interface_profile',
        "'ros2_control' needs clock_mode 'realtime' and leader_acceleration 'estimated' "
        '(ros2_control has no lockstep and joint_state_broadcaster no accelerations)',
    )
    sensor_delay = declare(
        node,
        'sensor_delay_steps',
        SCENARIO_DELAY,
        f"Transport delay n of the wrench [control steps], 0..{MAX_DELAY_STEPS}; {SCENARIO_DELAY} = the scenario's "
        "sensor.delay_steps. Must equal the wall sensor node's delay_steps (the reading stamped t_k-n is step k's)",
        value_range=(SCENARIO_DELAY, MAX_DELAY_STEPS),
    )
    reject_unknown_parameters(node)
    params = FollowerParameters(
        scenario_file,
        '/' + fns.strip('/'),
        '/' + lns.strip('/'),
        fprefix,
        lprefix,
        acc_source,
        clock_mode,
        world_frame,
        safety,
        profile,
        effort_controller,
        ft_broadcaster,
        sensor_delay,
    )
    return params, float(target_timeout)


def scenario_control_values(config: HybridConfig) -> dict[str, list[Any]]:
    """S_f and the gains of a scenario, as the parameters hold them."""
    values: dict[str, list[Any]] = {'selection_force': [int(x) for x in config.selection_force]}
    values.update({name: [float(x) for x in getattr(config.gains, name)] for name in GAIN_NAMES})
    return values


def resolve_control_parameters(node: Node, config: HybridConfig) -> None:
    """Configure: every unset S_f / gain parameter takes the scenario's value (a set one keeps its own)."""
    unset = [
        Parameter(name, value=value)
        for name, value in scenario_control_values(config).items()
        if node.get_parameter(name).type_ == Parameter.Type.NOT_SET
    ]
    if unset:
        result = node.set_parameters_atomically(unset)
        if not result.successful:
            raise ParameterError(result.reason)


def config_from_parameters(node: Node, base: HybridConfig) -> HybridConfig:
    """``base`` with the node's current S_f and gains."""
    selection = np.array(node.get_parameter('selection_force').value, dtype=float)
    gains = HybridGains(*(np.array(node.get_parameter(n).value, dtype=float) for n in GAIN_NAMES))
    return replace(base, gains=gains, selection_force=selection)


def safety_update(params: list[Parameter]) -> dict[str, Any]:
    """The runtime safety parameters in a (validated) set, as the values :class:`SafetyParams` holds."""
    return {p.name: float(p.value) for p in params if p.name in RUNTIME_SAFETY}
