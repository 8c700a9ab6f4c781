"""The follower controller's own topic profile: its subscriptions (inputs) and its command publisher (output).

The topics, types and QoS are those of the graph specification (:mod:`hybrid_common.graph`), in the
namespaces of the node's parameters. Each callback turns one message into validated values
(:mod:`hybrid_common.validation`: the stamp's step first, then the content) and hands them to the
controller (:class:`FollowerInputs`); a message that is malformed, or that the controller refuses (out
of order, ...), is dropped and counted with its reason and topic. Another interface profile (for
example ros2_control's ``/joint_states``, ``/<broadcaster>/wrench`` and ``/<controller>/commands``) is
a class with the same three methods :meth:`FollowerTopics.open`, :meth:`~FollowerTopics.close` and
:meth:`~FollowerTopics.publish_command`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
from geometry_msgs.msg import WrenchStamped
from hybrid_common.conversions import JointStateWriter, wrench_vector
from hybrid_common.graph import (
    CONTROLLER,
    JOINT_COMMAND,
    JOINT_STATE_FULL,
    JOINT_STATES,
    TARGET_WRENCH,
    WRENCH,
    TopicSpec,
)
from hybrid_common.stamps import period_ns, stamp_to_ns, step_stamp
from hybrid_common.validation import MessageError, joint_vectors, step_of, target_force
from hybrid_common.validation import wrench as valid_wrench
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory


class FollowerInputs(Protocol):
    """What an interface profile hands validated inputs to (the follower node): each sample with the
    control step k its stamp names and its monotonic arrival time. The ``accept_*`` methods raise
    :class:`~hybrid_common.validation.MessageError` for a sample they refuse (out of order)."""

    def accept_leader_state(self, k: int, q: np.ndarray, qd: np.ndarray, now_ns: int) -> None: ...
    def accept_leader_acceleration(self, k: int, qdd: np.ndarray, now_ns: int) -> None: ...
    def accept_follower_state(self, k: int, q: np.ndarray, qd: np.ndarray, now_ns: int) -> None: ...
    def accept_wrench(self, k: int, wrench: np.ndarray, now_ns: int) -> None: ...
    def accept_target(self, force: np.ndarray | None) -> None: ...
    def reject(self, exc: MessageError, topic: str) -> None: ...


class TopicProfile:
    """What every interface profile shares: the subscriptions and the command publisher it made on the node."""

    _node: LifecycleNode
    _subs: list[Any]
    _command_pub: Any

    def close(self) -> None:
        """Remove the subscriptions and the command publisher (lifecycle cleanup)."""
        for sub in self._subs:
            self._node.destroy_subscription(sub)
        self._subs = []
        if self._command_pub is not None:
            self._node.destroy_lifecycle_publisher(self._command_pub)
            self._command_pub = None


class FollowerTopics(TopicProfile):
    """The own-topic profile of one follower controller (see the module docstring)."""

    def __init__(
        self,
        node: LifecycleNode,
        inputs: FollowerInputs,
        namespaces: tuple[str, str],
        joint_names: tuple[Sequence[str], Sequence[str]],
        frames: tuple[str, Sequence[str]],
        clock_mode: str,
        measured_acceleration: bool,
        period: float,
    ) -> None:
        """``namespaces`` = (follower, leader), ``joint_names`` = (follower's, leader's), ``frames`` = (the
        wrench's sensor frame, the frame ids accepted on target_wrench), ``period``: the control period."""
        self._node = node
        self._inputs = inputs
        self.follower_namespace, self.leader_namespace = namespaces
        self.follower_names, self.leader_names = joint_names
        self.sensor_frame, self.target_frames = frames
        self.clock_mode = clock_mode
        self.measured_acceleration = measured_acceleration
        self.period_ns = period_ns(period)
        self._subs: list[Any] = []
        self._command_pub: Any = None
        self._command = JointStateWriter(self.follower_names)  # reused message (rclpy serializes on publish)

    # --- the profile's interface ----------------------------------------------------------------
    def open(self) -> None:
        """Subscribe to the inputs, then create the command publisher (last: the lockstep clock takes a
        matched command publisher as 'controller is up')."""
        fns, lns = self.follower_namespace, self.leader_namespace
        self._subs = [
            self._subscribe(JOINT_STATES, lns, self._on_leader_state),
            self._subscribe(JOINT_STATES, fns, self._on_follower_state),
            self._subscribe(WRENCH, fns, self._on_wrench),
            self._subscribe(TARGET_WRENCH, fns, self._on_target),
        ]
        if self.measured_acceleration:
            self._subs.append(self._subscribe(JOINT_STATE_FULL, lns, self._on_leader_full))
        self._command_pub = self._node.create_lifecycle_publisher(
            JOINT_COMMAND.msg_type, JOINT_COMMAND.in_namespace(fns), JOINT_COMMAND.profile
        )

    def publish_command(self, k: int, period: float, tau: np.ndarray) -> None:
        """τ for the follower state t_k (``effort``, joint order of the follower's names; stamp t_k)."""
        self._command_pub.publish(self._command.fill(step_stamp(k, period), effort=tau))

    # --- inputs ---------------------------------------------------------------------------------------
    def _subscribe(self, spec: TopicSpec, namespace: str, callback: Callable[[Any], None]) -> Any:
        topic = spec.in_namespace(namespace)

        def guarded(msg: Any) -> None:
            try:
                callback(msg)
            except MessageError as exc:
                self._inputs.reject(exc, topic)

        return self._node.create_subscription(
            spec.msg_type, topic, guarded, spec.reader_profile(CONTROLLER, self.clock_mode)
        )

    def _step(self, msg: Any, what: str) -> int:
        return step_of(stamp_to_ns(msg.header.stamp), self.period_ns, what)

    def _on_leader_state(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        k = self._step(msg, 'leader joint_states')
        q, qd = joint_vectors(
            msg.name, {'position': msg.position, 'velocity': msg.velocity}, self.leader_names, 'leader joint_states'
        ).values()
        self._inputs.accept_leader_state(k, q, qd, now)

    def _on_leader_full(self, msg: JointTrajectory) -> None:
        now = time.monotonic_ns()
        k = self._step(msg, 'leader joint_state_full')
        if len(msg.points) != 1:
            raise MessageError(
                'empty' if not msg.points else 'length',
                f'leader joint_state_full: expected exactly one point, got {len(msg.points)}',
            )
        what = 'leader joint_state_full'
        fields = {'accelerations': msg.points[0].accelerations}
        acc = joint_vectors(msg.joint_names, fields, self.leader_names, what)['accelerations']
        self._inputs.accept_leader_acceleration(k, acc, now)

    def _on_follower_state(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        k = self._step(msg, 'follower joint_states')
        q, qd = joint_vectors(
            msg.name, {'position': msg.position, 'velocity': msg.velocity}, self.follower_names, 'follower joint_states'
        ).values()
        self._inputs.accept_follower_state(k, q, qd, now)

    def _on_wrench(self, msg: WrenchStamped) -> None:
        now = time.monotonic_ns()
        k = self._step(msg, 'wrench')
        w = valid_wrench(wrench_vector(msg.wrench), msg.header.frame_id, self.sensor_frame)
        self._inputs.accept_wrench(k, w, now)

    def _on_target(self, msg: WrenchStamped) -> None:
        self._inputs.accept_target(target_force(wrench_vector(msg.wrench), msg.header.frame_id, self.target_frames))
