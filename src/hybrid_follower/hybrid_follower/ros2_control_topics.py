"""The follower controller's ros2_control interface profile (``interface_profile: ros2_control``, realtime).

The same three methods as :class:`hybrid_follower.follower_topics.FollowerTopics` (``open``, ``close``,
``publish_command``), on the conventions of :mod:`hybrid_common.ros2_control`:

    sub ``/<follower>/joint_states``            joint_state_broadcaster: every joint, any order; the arm's joints are
                                                picked by their URDF names (extra joints, e.g. fingers, ignored)
    sub ``/<leader>/joint_states``              the leader robot's joint_state_broadcaster
    sub ``/<follower>/<ft_broadcaster>/wrench`` force_torque_sensor_broadcaster (frame = the scenario's sensor frame)
    sub ``/<follower>/target_wrench``           as in the native profile (the operator's override)
    pub ``/<follower>/<effort_controller>/commands``  std_msgs/Float64MultiArray, efforts in the arm's joint order

No joint_state_broadcaster publishes accelerations, so this profile needs ``leader_acceleration: estimated``.
Broadcaster stamps are the controller manager's clock, not our step grid: a sample's step is counted
from the first stamp of its robot (k = round((stamp - first) / T)); the follower's state and wrench of one
controller-manager update carry the same stamp, which is what the realtime pairing needs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from hybrid_common.conversions import wrench_vector
from hybrid_common.graph import CONTROLLER, TARGET_WRENCH
from hybrid_common.ros2_control import (
    JOINT_STATES_TOPIC,
    ROS2_CONTROL_QOS,
    StepCounter,
    broadcast_vectors,
    commands_topic,
    wrench_topic,
)
from hybrid_common.stamps import period_ns, stamp_to_ns
from hybrid_common.validation import MessageError, target_force
from hybrid_common.validation import wrench as valid_wrench
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hybrid_follower.follower_topics import FollowerInputs, TopicProfile


class Ros2ControlTopics(TopicProfile):
    """The ros2_control profile of one follower controller (see the module docstring)."""

    def __init__(
        self,
        node: LifecycleNode,
        inputs: FollowerInputs,
        namespaces: tuple[str, str],
        joint_names: tuple[Sequence[str], Sequence[str]],
        frames: tuple[str, Sequence[str]],
        period: float,
        effort_controller: str,
        ft_broadcaster: str,
    ) -> None:
        """``joint_names`` = (follower's, leader's) URDF joint names, ``frames`` = (sensor frame, target frames)."""
        self._node = node
        self._inputs = inputs
        self.follower_namespace, self.leader_namespace = namespaces
        self.follower_names, self.leader_names = list(joint_names[0]), list(joint_names[1])
        self.sensor_frame, self.target_frames = frames
        self.effort_controller, self.ft_broadcaster = effort_controller, ft_broadcaster
        self._follower_steps = StepCounter(period_ns(period))
        self._leader_steps = StepCounter(period_ns(period))
        self._subs: list[Any] = []
        self._command_pub: Any = None
        self._command = Float64MultiArray()

    def _topic(self, namespace: str, name: str) -> str:
        return f'{namespace.rstrip("/")}/{name}'

    def open(self) -> None:
        fns, lns = self.follower_namespace, self.leader_namespace
        self._subs = [
            self._subscribe(JointState, self._topic(lns, JOINT_STATES_TOPIC), self._on_leader_state),
            self._subscribe(JointState, self._topic(fns, JOINT_STATES_TOPIC), self._on_follower_state),
            self._subscribe(WrenchStamped, self._topic(fns, wrench_topic(self.ft_broadcaster)), self._on_wrench),
        ]
        target = TARGET_WRENCH.in_namespace(fns)
        self._subs.append(
            self._node.create_subscription(
                TARGET_WRENCH.msg_type,
                target,
                self._guard(self._on_target, target),
                TARGET_WRENCH.reader_profile(CONTROLLER, 'realtime'),
            )
        )
        self._command_pub = self._node.create_lifecycle_publisher(
            Float64MultiArray, self._topic(fns, commands_topic(self.effort_controller)), ROS2_CONTROL_QOS
        )

    def publish_command(self, k: int, period: float, tau: np.ndarray) -> None:
        """τ in the arm's joint order (the effort controller's ``joints``); no stamp in Float64MultiArray."""
        self._command.data = [float(v) for v in tau]
        self._command_pub.publish(self._command)

    # --- inputs ---------------------------------------------------------------------------------------
    def _guard(self, callback: Callable[[Any], None], topic: str) -> Callable[[Any], None]:
        def guarded(msg: Any) -> None:
            try:
                callback(msg)
            except MessageError as exc:
                self._inputs.reject(exc, topic)

        return guarded

    def _subscribe(self, msg_type: type, topic: str, callback: Callable[[Any], None]) -> Any:
        return self._node.create_subscription(msg_type, topic, self._guard(callback, topic), ROS2_CONTROL_QOS)

    def _on_leader_state(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        k = self._leader_steps(stamp_to_ns(msg.header.stamp), 'leader joint_states')
        fields = broadcast_vectors(
            msg.name, {'position': msg.position, 'velocity': msg.velocity}, self.leader_names, 'leader joint_states'
        )
        self._inputs.accept_leader_state(k, fields['position'], fields['velocity'], now)

    def _on_follower_state(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        k = self._follower_steps(stamp_to_ns(msg.header.stamp), 'follower joint_states')
        fields = broadcast_vectors(
            msg.name, {'position': msg.position, 'velocity': msg.velocity}, self.follower_names, 'joint_states'
        )
        self._inputs.accept_follower_state(k, fields['position'], fields['velocity'], now)

    def _on_wrench(self, msg: WrenchStamped) -> None:
        now = time.monotonic_ns()
        k = self._follower_steps(stamp_to_ns(msg.header.stamp), 'wrench')
        self._inputs.accept_wrench(
            k, valid_wrench(wrench_vector(msg.wrench), msg.header.frame_id, self.sensor_frame), now
        )

    def _on_target(self, msg: WrenchStamped) -> None:
        self._inputs.accept_target(target_force(wrench_vector(msg.wrench), msg.header.frame_id, self.target_frames))
