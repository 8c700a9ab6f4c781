"""Input bookkeeping shared by the nodes: dropped-message counters and the once-per-state input."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState

from hybrid_common.conversions import joint_state_vectors
from hybrid_common.stamps import stamp_to_ns
from hybrid_common.validation import MessageError, StepReference, new_counts, step_of


class CountsDrops:
    """Mixin for nodes holding a :class:`DropCounter` in ``self._drops``: ``dropped``, ``dropped_by_reason``."""

    _drops: DropCounter

    @property
    def dropped(self) -> int:
        return self._drops.total

    @property
    def dropped_by_reason(self) -> dict[str, int]:
        return dict(self._drops.by_reason)


class DropCounter:
    """Counts dropped messages per reason (:data:`DROP_REASONS`) and logs them, throttled per reason.

    ``total`` and ``by_reason`` are what the nodes expose (``node.dropped``, ``node.dropped_by_reason``);
    ``last`` is the newest drop, :class:`LastDrop` (None before the first), which the follower reports
    on ``/diagnostics`` so that the sender of a rejected message learns why.
    The first drop of each reason is logged at once, later ones at most every ``throttle_s`` seconds,
    with the running count of that reason.
    """

    def __init__(self, logger: Any, throttle_s: float = 1.0) -> None:
        self.logger = logger
        self.throttle_s = throttle_s
        self.total = 0
        self.by_reason = new_counts()
        self.last: LastDrop | None = None
        self._logged: dict[str, float] = {}

    def __call__(self, reason: str, detail: str, topic: str = '') -> None:
        """Count one drop; ``topic``: the topic the message came on ('' for a buffered sample never paired)."""
        if reason not in self.by_reason:
            raise ValueError(f'unknown drop reason {reason!r}')
        self.total += 1
        self.by_reason[reason] += 1
        self.last = LastDrop(reason, topic, detail)
        now = time.monotonic()
        last = self._logged.get(reason)
        if last is None or now - last >= self.throttle_s:
            self._logged[reason] = now
            self.logger.warning(
                f'dropped [{reason}] ({self.by_reason[reason]} for this reason, {self.total} in all): {detail}'
            )

    def exc(self, exc: MessageError, topic: str = '') -> None:
        self(exc.reason, str(exc), topic)


@dataclass(frozen=True)
class LastDrop:
    """The newest dropped message: its reason (:data:`DROP_REASONS`), the topic it came on, and what was wrong."""

    reason: str
    topic: str
    detail: str


MAX_LEAD_PERIODS = 10
"""A state stamped further ahead than this of the newest accepted step is 'stamp_future'."""


class StateInput:
    """The joint states of one arm for a node that answers each exactly once, in stamp order (the
    leader controller, the wrist sensor): :meth:`accept` gives the step and (q, q̇) of a state, or
    None after counting why it was dropped (not newer than the last one, more than
    :data:`MAX_LEAD_PERIODS` ahead, malformed; see :mod:`hybrid_common.validation`)."""

    def __init__(self, period_ns: int, realtime: bool, joint_names: Sequence[str], drops: DropCounter) -> None:
        self.period_ns = period_ns
        self.joint_names = joint_names
        self.last_k = -1
        self._reference = StepReference(period_ns, realtime)
        self._drops = drops

    def accept(self, msg: JointState) -> tuple[int, np.ndarray, np.ndarray] | None:
        try:
            k = step_of(stamp_to_ns(msg.header.stamp), self.period_ns, 'joint_states', last=self.last_k)
            self._reference.check_future(k, time.monotonic_ns(), MAX_LEAD_PERIODS, 'joint_states')
            q, qd = joint_state_vectors(msg, self.joint_names, ('position', 'velocity'))
        except MessageError as exc:
            self._drops.exc(exc)
            return None
        self._reference.observe(k, time.monotonic_ns())
        self.last_k = k
        return k, q, qd
