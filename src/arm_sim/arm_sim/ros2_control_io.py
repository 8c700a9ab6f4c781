"""The plant node's ros2_control interface profile (``interface_profile: ros2_control``, realtime only).

The plant then behaves as a robot under ros2_control does (:mod:`hybrid_common.ros2_control`), so a
controller configured for that profile can be tested against it:

    pub ``joint_states``             sensor_msgs/JointState as joint_state_broadcaster: the robot's URDF joint
                                     names (the thesis arm ``joint_1..6``), locked joints included at their value
                                     (extra joints a controller must ignore), position/velocity/effort
    pub ``<ft_broadcaster>/wrench``  follower: geometry_msgs/WrenchStamped as force_torque_sensor_broadcaster, the
                                     sensor's raw reading (wrench on the sensor, sensor frame; no noise/bias/filter)
    sub ``<effort_controller>/commands``  std_msgs/Float64MultiArray as JointGroupEffortController: one effort per
                                     arm joint in the robot's joint order, applied from its arrival (zero-order hold)

All on :data:`hybrid_common.ros2_control.ROS2_CONTROL_QOS`. A Float64MultiArray carries no stamp: a command
counts for the step whose state was published last. Malformed commands are dropped and counted.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from hybrid_common.conversions import JointStateWriter, set_wrench
from hybrid_common.ros2_control import (
    JOINT_STATES_TOPIC,
    ROS2_CONTROL_QOS,
    command_vector,
    commands_topic,
    wrench_topic,
)
from hybrid_common.stamps import step_stamp
from hybrid_common.validation import MessageError
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from arm_sim.contact import world_to_sensor
from arm_sim.urdf_robot import UrdfRobotConfig


def broadcast_joint_names(model: Any) -> tuple[list[str], np.ndarray]:
    """(every joint name joint_state_broadcaster would list, the locked joints' fixed positions)."""
    names = list(model.joint_names)
    config = model.config
    locked = list(config.locked_joints) if isinstance(config, UrdfRobotConfig) else []
    return names + [name for name, _ in locked], np.array([value for _, value in locked], dtype=float)


def sensor_frame_reading(node: Any) -> np.ndarray:
    """The follower's raw F/T reading: MuJoCo's own sensor, or the builtin contact wrench in the sensor frame."""
    plant = node.plant
    if hasattr(plant, 'sensor_wrench'):
        return plant.sensor_wrench()
    wrench = plant.contact_wrench(plant.q, plant.qd)  # world, about the tool point (F on the environment)
    rotation, _ = node.model.flange_pose(node._hold_data, plant.q)
    return node.model.tool_wrench_in_sensor_frame(world_to_sensor(wrench, rotation))


class Ros2ControlPlantIO:
    """Mixin of :class:`arm_sim.plant_node.PlantNode`: the publishers and subscription of the profile."""

    def _connect_ros2_control(self: Any, effort_controller: str, ft_broadcaster: str) -> None:
        names, self._locked_positions = broadcast_joint_names(self.model)
        self._broadcast_msg = JointStateWriter(names)
        self._broadcast_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, ROS2_CONTROL_QOS)
        self._ft_pub = None
        if self.arm == 'follower':
            self._ft_msg = WrenchStamped()
            self._ft_msg.header.frame_id = self.sensor_frame
            self._ft_pub = self.create_publisher(WrenchStamped, wrench_topic(ft_broadcaster), ROS2_CONTROL_QOS)
        self._commands_sub = self.create_subscription(
            Float64MultiArray, commands_topic(effort_controller), self._on_commands, ROS2_CONTROL_QOS
        )

    def _publish_ros2_control_state(self: Any) -> None:
        p = self.plant
        stamp = step_stamp(self.k, self.period)
        locked = self._locked_positions
        n = len(locked)
        q = np.concatenate([p.q, locked]) if n else p.q
        qd = np.concatenate([p.qd, np.zeros(n)]) if n else p.qd
        tau = np.concatenate([p.tau, np.zeros(n)]) if n else p.tau
        self._broadcast_pub.publish(self._broadcast_msg.fill(stamp, q, qd, tau))
        self._published_k = self.k
        self._published_at = time.monotonic()
        if self._ft_pub is not None:
            self._ft_msg.header.stamp = stamp
            set_wrench(self._ft_msg.wrench, sensor_frame_reading(self))
            self._ft_pub.publish(self._ft_msg)

    def _on_commands(self: Any, msg: Float64MultiArray) -> None:
        arrived = time.monotonic()
        try:
            tau = command_vector(msg.data, self.model.n_joints, commands_topic(self.effort_controller))
        except MessageError as exc:
            self._drops(exc.reason, str(exc))
            return
        self._accept_realtime_command(tau, self.k, arrived)
