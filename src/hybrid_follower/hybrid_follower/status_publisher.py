"""The follower controller's status on the graph: five typed topics per step and ``/diagnostics``.

The interface (topics, fields, diagnostic keys) is documented in :mod:`hybrid_follower.follower_node`;
the diagnostic values are built by :class:`hybrid_follower.status.StatusReport`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistStamped
from hybrid_common.conversions import set_twist, set_wrench
from hybrid_common.graph import (
    DIAGNOSTICS,
    FORCE,
    FORCE_DESIRED,
    FORCE_ERROR,
    POSE_ERROR,
    STATUS_TOPICS,
    VELOCITY_ERROR,
)
from hybrid_common.inputs import LastDrop
from hybrid_common.stamps import step_stamp
from rclpy.duration import Duration
from rclpy.node import Node

from hybrid_follower.safety import FLAG, MODE_FAULT, MODE_HYBRID, StepOutput
from hybrid_follower.status import StatusReport

DIAGNOSTICS_PERIOD_S = 1.0
"""The newest report is published at least this often (wall clock), besides every change."""

Counters = Callable[[], tuple[Mapping[str, int], Mapping[str, int]]]
"""Returns (dropped per reason, steps per flag) as they are now."""


def diagnostic_status(report: StatusReport, name: str, hardware_id: str) -> DiagnosticStatus:
    """One follower's ``DiagnosticStatus`` for ``report``."""
    return DiagnosticStatus(
        level=bytes([report.level]),
        name=name,
        message=report.message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=v) for k, v in report.values()],
    )


class StatusPublisher:
    """Publishes one follower controller's status.

    Per computed step: ``force``, ``force_desired``, ``force_error`` (WrenchStamped) and ``pose_error``,
    ``velocity_error`` (TwistStamped) in the follower's namespace, stamped t_k, frame ``frame_id``.
    ``/diagnostics``: the :class:`StatusReport` whenever mode, flags or a counter differs from the last
    one published, every :data:`DIAGNOSTICS_PERIOD_S` (the newest report with the current counters),
    for each own-state watchdog report and once more from :meth:`flush` (node shutdown). Before the
    first step a heartbeat is published only once a message was dropped (step -1, mode ``idle_mode``),
    so that a rejected message is reported whatever the controller is doing. The newest drop
    (``last_drop``) is in every report.
    """

    def __init__(
        self,
        node: Node,
        namespace: str,
        frame_id: str,
        period: float,
        counters: Counters,
        last_drop: Callable[[], LastDrop | None] = lambda: None,
        idle_mode: int = MODE_HYBRID,
    ) -> None:
        self._node = node
        self._period = period
        self._counters = counters
        self._last_drop = last_drop
        self._idle_mode = idle_mode
        self._typed: dict[str, tuple[Any, Any, Any, Callable[[Any, np.ndarray], None]]] = {}
        for spec in STATUS_TOPICS:  # reused messages (rclpy serializes on publish)
            msg = spec.msg_type()
            msg.header.frame_id = frame_id
            target, fill = (msg.twist, set_twist) if spec.msg_type is TwistStamped else (msg.wrench, set_wrench)
            pub = node.create_publisher(spec.msg_type, spec.in_namespace(namespace), spec.profile)
            self._typed[spec.name] = (pub, msg, target, fill)
        self._diagnostics = node.create_publisher(DIAGNOSTICS.msg_type, DIAGNOSTICS.name, DIAGNOSTICS.profile)
        self.name = f'{namespace}/{node.get_name()}'
        self.hardware_id = namespace.strip('/')
        # what the newest report is about: (step, mode, flags, leader age, wrench age); None before any
        self._step: tuple[int, int, int, float, float] | None = None
        self._published_state: tuple | None = None  # (mode, flags, counters) of the last report published
        self._timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.heartbeat)

    def _report(self, step: int, mode: int, flags: int, leader_age_s: float, wrench_age_s: float) -> StatusReport:
        dropped, flag_steps = self._counters()
        last = self._last_drop()
        drop = ('', '', '') if last is None else (last.reason, last.topic, last.detail)
        return StatusReport(step, mode, flags, dict(dropped), dict(flag_steps), leader_age_s, wrench_age_s, *drop)

    def step(self, k: int, out: StepOutput, leader_age_s: float, wrench_age_s: float) -> None:
        """Step k was computed: its typed status, and its report when mode, flags or a counter changed."""
        stamp = step_stamp(k, self._period)
        values = {
            FORCE.name: out.force,
            FORCE_DESIRED.name: out.force_desired,
            FORCE_ERROR.name: out.force_error,
            POSE_ERROR.name: out.pose_error,
            VELOCITY_ERROR.name: out.velocity_error,
        }
        for name, (pub, msg, target, fill) in self._typed.items():
            msg.header.stamp = stamp
            fill(target, values[name])
            pub.publish(msg)
        self._step = (k, out.mode, out.flags, leader_age_s, wrench_age_s)
        dropped, flag_steps = self._counters()
        state = (out.mode, out.flags, tuple(dropped.values()), tuple(flag_steps.values()))
        if state != self._published_state:  # compared without building the report (every step)
            self._publish(self._report(*self._step))

    def own_state_stale(self) -> None:
        """The own-state watchdog fired: mode fault, flag state_stale, about the last computed step."""
        k, _, _, leader_age_s, wrench_age_s = self._step or (-1, MODE_FAULT, 0, math.nan, math.nan)
        self._step = (k, MODE_FAULT, FLAG['state_stale'], leader_age_s, wrench_age_s)
        self._publish(self._report(*self._step))

    def heartbeat(self) -> None:
        """The newest report with the current counters (before the first step or watchdog report: only
        once a message was dropped)."""
        if self._step is not None:
            self._publish(self._report(*self._step))
        elif self._last_drop() is not None:
            self._publish(self._report(-1, self._idle_mode, 0, math.nan, math.nan))

    def _publish(self, report: StatusReport) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = step_stamp(max(report.step, 0), self._period)
        msg.status = [diagnostic_status(report, self.name, self.hardware_id)]
        self._diagnostics.publish(msg)
        self._published_state = (
            report.mode,
            report.flags,
            tuple(report.dropped_by_reason.values()),
            tuple(report.flag_steps.values()),
        )

    def destroy(self) -> None:
        """Remove the publishers and the heartbeat timer from the node (lifecycle cleanup)."""
        self._timer.cancel()
        self._node.destroy_timer(self._timer)
        for pub in [t[0] for t in self._typed.values()] + [self._diagnostics]:
            self._node.destroy_publisher(pub)

    def flush(self, timeout_s: float = 1.0) -> None:
        """Node shutdown: the final report (so a bag holds the final counters), then wait (bounded)
        until the subscribers have every status message."""
        self._timer.cancel()
        self.heartbeat()
        deadline = time.monotonic() + timeout_s
        for pub in [t[0] for t in self._typed.values()] + [self._diagnostics]:
            pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
