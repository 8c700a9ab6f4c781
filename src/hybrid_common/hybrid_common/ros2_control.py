"""The ros2_control interface profile: topics, types, QoS and conversions as ros2_control's controllers use them.

A real arm (UR, Franka, KUKA) or a Gazebo/MuJoCo simulation run under ros2_control exposes, per robot
(in the controller manager's namespace):

* ``joint_states`` (sensor_msgs/JointState) from ``joint_state_broadcaster``: every joint of the robot in one
  message, in any order (the URDF's names), position/velocity/effort;
* ``<broadcaster>/wrench`` (geometry_msgs/WrenchStamped) from ``force_torque_sensor_broadcaster``: the F/T
  sensor's wrench in its frame;
* ``<controller>/commands`` (std_msgs/Float64MultiArray) read by ``effort_controllers/JointGroupEffortController``
  (a ``forward_command_controller``): one effort per joint, in the order of the controller's ``joints`` parameter.

All three use the system-default QoS of rclcpp (reliable, volatile, keep last 10): :data:`ROS2_CONTROL_QOS`.
No acceleration is published, so a follower on this profile estimates the leader's q̈ by finite difference
(``leader_acceleration: estimated``). Pure: conversions raise :class:`hybrid_common.validation.MessageError`
(dropped and counted by the node), no rclpy node is created here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hybrid_common.validation import MessageError

INTERFACE_PROFILES = ('native', 'ros2_control')
"""``interface_profile`` of the plant and controller nodes: this project's topics, or ros2_control's."""
JOINT_STATES_TOPIC = 'joint_states'
"""joint_state_broadcaster's topic (relative: the robot's namespace)."""
DEFAULT_FT_BROADCASTER = 'force_torque_sensor_broadcaster'
"""Default name of the force_torque_sensor_broadcaster (its topic is ``<name>/wrench``)."""
DEFAULT_EFFORT_CONTROLLER = 'effort_controller'
"""Default name of the JointGroupEffortController (its topic is ``<name>/commands``)."""
ROS2_CONTROL_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)
"""rclcpp's SystemDefaultsQoS as the broadcasters and forward_command_controller use it."""


def wrench_topic(broadcaster: str) -> str:
    """``<broadcaster>/wrench``."""
    return f'{_name(broadcaster, "force torque broadcaster")}/wrench'


def commands_topic(controller: str) -> str:
    """``<controller>/commands``."""
    return f'{_name(controller, "effort controller")}/commands'


def _name(value: str, what: str) -> str:
    name = value.strip('/')
    if not name or any(c.isspace() for c in name):
        raise ValueError(f'{what} name: expected a ROS name, got {value!r}')
    return name


def broadcast_vectors(
    names: Sequence[str], fields: dict[str, Sequence[float]], wanted: Sequence[str], what: str
) -> dict[str, np.ndarray]:
    """The ``fields`` (position/velocity/effort arrays of a JointState) of the ``wanted`` joints, in that order.

    As joint_state_broadcaster publishes: every joint of the robot, any order; joints not wanted are ignored.
    Raises MessageError (reason ``names``/``length``/``non_finite``) for a missing joint, a field shorter than
    ``names`` or a non-finite value of a wanted joint."""
    index = {name: i for i, name in enumerate(names)}
    if len(index) != len(names):
        raise MessageError('names', f'{what}: duplicate joint names {list(names)}')
    missing = [name for name in wanted if name not in index]
    if missing:
        raise MessageError('names', f'{what}: joints {missing} missing (has {list(names)})')
    picks = [index[name] for name in wanted]
    out = {}
    for field, values in fields.items():
        if len(values) != len(names):
            raise MessageError('length', f'{what}.{field}: {len(values)} values for {len(names)} joints')
        vector = np.asarray(values, dtype=float)[picks]
        if not np.isfinite(vector).all():
            raise MessageError('non_finite', f'{what}.{field}: non-finite value')
        out[field] = vector
    return out


def command_vector(data: Sequence[float], joint_count: int, what: str = 'commands') -> np.ndarray:
    """The efforts of a Float64MultiArray command (the controller's joint order); MessageError if malformed."""
    values = np.asarray(data, dtype=float)
    if values.shape != (joint_count,):
        raise MessageError('length', f'{what}: expected {joint_count} efforts, got {len(values)}')
    if not np.isfinite(values).all():
        raise MessageError('non_finite', f'{what}: non-finite effort')
    return values


class StepCounter:
    """k of a stamp, counted from the first stamp seen: k = round((stamp - first) / T), never negative."""

    def __init__(self, period_ns_: int) -> None:
        self.period_ns = period_ns_
        self.origin: int | None = None

    def __call__(self, stamp_ns: int, what: str) -> int:
        if self.origin is None:
            self.origin = stamp_ns
        k = round((stamp_ns - self.origin) / self.period_ns)
        if k < 0:
            raise MessageError('stamp_backwards', f'{what}: stamp before the first one ({stamp_ns} < {self.origin})')
        return k
