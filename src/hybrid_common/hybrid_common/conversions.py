"""Message <-> numpy conversions shared by the nodes (bit-exact, no rounding)."""

from __future__ import annotations

import array
from collections.abc import Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from hybrid_common import validation
from hybrid_common.validation import MessageError


def float_array(values: np.ndarray | Sequence[float]) -> array.array:
    """A float64 ``array.array`` for a ``float64[]`` message field (one memory copy, bit-exact)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).tobytes())


def joint_state(
    stamp: Time,
    names: Sequence[str],
    position: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
    effort: np.ndarray | None = None,
) -> JointState:
    """A new JointState (a node that publishes every step reuses one: :class:`JointStateWriter`)."""
    return JointStateWriter(names).fill(stamp, position, velocity, effort)


class JointStateWriter:
    """One reused JointState for a publisher that sends the same joint names every step.

    rclpy serializes a message inside ``publish()``, so the object can be refilled for the next
    step; building a new JointState (header, name list) costs more than the controller's own math.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.msg = JointState()
        self.msg.name = list(names)

    def fill(
        self,
        stamp: Time,
        position: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
        effort: np.ndarray | None = None,
    ) -> JointState:
        msg = self.msg
        msg.header.stamp = stamp
        msg.position = float_array(position) if position is not None else array.array('d')
        msg.velocity = float_array(velocity) if velocity is not None else array.array('d')
        msg.effort = float_array(effort) if effort is not None else array.array('d')
        return msg


def check_names(msg: JointState, names: Sequence[str]) -> None:
    """Joint names, when given, must be ours in our order (an empty list means 'in order')."""
    if len(msg.name) and list(msg.name) != list(names):
        raise MessageError('names', f'joint names {list(msg.name)} differ from the expected {list(names)}')


def joint_state_vectors(
    msg: JointState, names: Sequence[str], fields: Sequence[str], what: str = 'joint_states'
) -> list[np.ndarray]:
    """The requested fields of a JointState, validated and reordered by joint name (see ``validation``)."""
    out = validation.joint_vectors(msg.name, {f: getattr(msg, f) for f in fields}, names, what)
    return [out[f] for f in fields]


def wrench_vector(wrench: Any) -> np.ndarray:
    """geometry_msgs/Wrench -> [fx, fy, fz, mx, my, mz]."""
    f, m = wrench.force, wrench.torque
    return np.array([f.x, f.y, f.z, m.x, m.y, m.z], dtype=np.float64)


def set_wrench(wrench: Any, values: np.ndarray) -> None:
    """[fx, fy, fz, mx, my, mz] -> geometry_msgs/Wrench (in place)."""
    v = [float(x) for x in values]
    wrench.force.x, wrench.force.y, wrench.force.z = v[0], v[1], v[2]
    wrench.torque.x, wrench.torque.y, wrench.torque.z = v[3], v[4], v[5]


def set_twist(twist: Any, values: np.ndarray) -> None:
    """[vx, vy, vz, wx, wy, wz] -> geometry_msgs/Twist (in place): [0:3] linear, [3:6] angular."""
    v = [float(x) for x in values]
    twist.linear.x, twist.linear.y, twist.linear.z = v[0], v[1], v[2]
    twist.angular.x, twist.angular.y, twist.angular.z = v[3], v[4], v[5]
