"""A realtime node's counters on ``/diagnostics``: what a stall did to it, visible in the bag (docs/stalls.md).

The follower controller has its own, richer report (:mod:`hybrid_follower.status_publisher`); the plants
and the leader controller publish this one: one ``DiagnosticStatus`` per message, ``name`` = the node's
full name (``/follower/plant``), ``hardware_id`` = ``<arm>/<role>`` (``follower/plant``: never the bare
arm, which is the follower controller's report that the analysis reads by ``hardware_id``), ``values``
= the node's counters as KeyValue strings, ``level`` WARN while the node says it is degraded (a plant
under its own hold), else OK, ``message`` = the node's one-line summary. Published when a value changed
since the last message, checked every :data:`STATUS_PERIOD_S` and on :meth:`NodeStatus.update`, and
once more on :meth:`NodeStatus.flush` (shutdown), so the bag ends with the final counters.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from rclpy.node import Node

from hybrid_common.graph import DIAGNOSTICS

STATUS_PERIOD_S = 1.0
"""How often (wall clock) a node's counters are compared with the last ones published."""

Values = Callable[[], tuple[bool, str, Sequence[tuple[str, str]]]]
"""Returns (degraded, message, [(key, value), ...]) as they are now."""


class NodeStatus:
    """Publishes one node's counters on ``/diagnostics`` (see the module docstring)."""

    def __init__(self, node: Node, role: str, values: Values) -> None:
        arm = node.get_namespace().strip('/')
        self._name = f'{node.get_namespace().rstrip("/")}/{node.get_name()}'
        self._hardware_id = f'{arm}/{role}' if arm else role
        self._values = values
        self._node = node
        self._last: tuple[bool, str, tuple[tuple[str, str], ...]] | None = None
        self._pub = node.create_publisher(DIAGNOSTICS.msg_type, DIAGNOSTICS.name, DIAGNOSTICS.profile)
        self._timer = node.create_timer(STATUS_PERIOD_S, self.update)

    def update(self) -> None:
        """Publish the counters if anything differs from the last message."""
        degraded, message, values = self._values()
        now = (degraded, message, tuple(values))
        if now == self._last:
            return
        self._last = now
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if degraded else DiagnosticStatus.OK,
            name=self._name,
            message=message,
            hardware_id=self._hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in values],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)

    def flush(self, timeout_s: float = 1.0) -> None:
        """The final counters (shutdown), waited for until the subscribers have them (bounded)."""
        self._timer.cancel()
        self._last = None
        self.update()
        self._pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def destroy(self) -> None:
        """Remove the publisher and the timer (a managed node's cleanup; :meth:`flush` first)."""
        self._timer.cancel()
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._pub)
