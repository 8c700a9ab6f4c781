"""Publishing a realtime node's loop timing rows (:mod:`hybrid_common.loop_timing`) on ``loop_timing``."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import MultiArrayDimension

from hybrid_common.conversions import float_array
from hybrid_common.graph import TopicSpec
from hybrid_common.loop_timing import PUBLISH_EVERY_S, LoopTimingLog, layout_label

if TYPE_CHECKING:  # the mixin below is listed before Node in a node's bases: its super() is a Node
    _MixinBase = Node
else:
    _MixinBase = object


class LoopTimingPublisher:
    """Publishes a realtime node's :class:`hybrid_common.loop_timing.LoopTimingLog` on its ``*_loop_timing``
    topic of the graph specification (``spec``: type and QoS; ``name``: the topic name, default ``spec.name``).

    std_msgs/Float64MultiArray, about once a second and on :meth:`flush`: dim[0] = 'cycle' (rows),
    dim[1] = the column names joined by '|' (``hybrid_common.loop_timing``), data row-major.
    """

    def __init__(self, node: Node, fields: tuple[str, ...], spec: TopicSpec, name: str | None = None) -> None:
        self.log = LoopTimingLog(fields)
        self._label = layout_label(fields)
        self._msg_type = spec.msg_type
        self._node = node
        self._pub = node.create_publisher(spec.msg_type, name or spec.name, spec.profile)
        self._timer = node.create_timer(PUBLISH_EVERY_S, self.publish)

    def answered(self, k: int, start_ns: int) -> None:
        """A controller/sensor cycle: step ``k``'s callback started at ``start_ns`` and has just published."""
        log = self.log
        log.add(float(k), start_ns * 1e-9, log.period_since_last(start_ns), (time.monotonic_ns() - start_ns) * 1e-9)

    def publish(self) -> None:
        rows = self.log.drain()
        if not rows.size:
            return
        n, m = rows.shape
        msg = self._msg_type()
        msg.layout.dim = [
            MultiArrayDimension(label='cycle', size=n, stride=n * m),
            MultiArrayDimension(label=self._label, size=m, stride=m),
        ]
        msg.data = float_array(rows.ravel())
        self._pub.publish(msg)

    def destroy(self) -> None:
        """Remove the publisher and the timer from the node (a managed node's cleanup; :meth:`flush` first)."""
        self._timer.cancel()
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._pub)

    def flush(self, timeout_s: float = 1.0) -> None:
        """Publish what is left and wait (bounded) until the subscribers have it (node shutdown)."""
        self._timer.cancel()
        self.publish()
        self._pub.wait_for_all_acked(Duration(seconds=timeout_s))


class FlushesLoopTiming(_MixinBase):
    """Mixin for a node with a ``_timing`` (:class:`LoopTimingPublisher`, or None outside realtime):
    the rows not yet published go out, and are waited for, when the node is destroyed. List it
    before ``Node`` in the bases."""

    _timing: LoopTimingPublisher | None = None

    def destroy_node(self) -> None:
        if self._timing is not None:
            self._timing.flush()
        super().destroy_node()
