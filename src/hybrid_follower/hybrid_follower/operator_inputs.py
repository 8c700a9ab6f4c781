"""What an operator changes on a running follower controller, as pure state (no rclpy): the
``target_wrench`` override of F_d with its expiry, and the tare of the wrist F/T sensor.

Override. ``/<follower>/target_wrench`` sets the force part of F_d; the override expires
``timeout_s`` after its last message unless refreshed (a deadman: a tool that stops publishing must
not leave the arm pressing with the operator's force), ``timeout_s`` = 0: it never expires. It is
measured on the monotonic (wall) clock, on which the operator's publisher runs; in lockstep a graph
faster than real time therefore holds an override for more simulated time than ``timeout_s``. The
controller checks it at every computed step; ``~/clear_target`` clears it at once.

Tare. ``~/tare_sensor`` takes the newest valid reading as the offset subtracted from every later
one (sensor frame, all six components). That is right when the reading is only what the sensor adds by
itself: the arm at rest and out of contact, so the reading is the sensor's bias (offset, drift) plus the
tool's own weight at the current orientation. It is wrong in contact (the contact force would be
subtracted from every later reading, and the force loop would press harder by as much) and only
approximate after a large reorientation (the tool's weight then loads the sensor along other axes).
The tare holds until the next tare or the node's cleanup.
"""

from __future__ import annotations

import numpy as np


class TargetOverride:
    """The F_d force-part override [N, world frame] and its expiry (see the module docstring)."""

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s >= 0:
            raise ValueError(f'timeout_s: expected >= 0 (0 = never), got {timeout_s!r}')
        self.timeout_s = float(timeout_s)
        self.force: np.ndarray | None = None  # the override, None when none is set
        self._at_s = 0.0  # monotonic time of its last message [s]

    def set(self, force: np.ndarray, now_s: float) -> None:
        """A target message with a force part: set or refresh the override."""
        self.force = force
        self._at_s = now_s

    def clear(self) -> bool:
        """Clear the override; True if one was set."""
        was_set = self.force is not None
        self.force = None
        return was_set

    def age_s(self, now_s: float) -> float:
        """Time since the override's last message [s] (NaN without an override)."""
        return now_s - self._at_s if self.force is not None else float('nan')

    def expire(self, now_s: float) -> bool:
        """Clear the override if it is older than ``timeout_s``; True if it expired now."""
        if self.force is None or self.timeout_s == 0 or now_s - self._at_s <= self.timeout_s:
            return False
        self.force = None
        return True


class SensorTare:
    """The wrist F/T sensor's tare offset (sensor frame; see the module docstring)."""

    def __init__(self) -> None:
        self.offset: np.ndarray | None = None  # subtracted from every reading; None: not tared
        self.latest: np.ndarray | None = None  # the newest valid reading, before the tare

    def apply(self, reading: np.ndarray) -> np.ndarray:
        """A valid reading as the controller uses it: the reading itself (untared) or minus the offset."""
        self.latest = reading
        return reading if self.offset is None else reading - self.offset

    def tare(self) -> np.ndarray | None:
        """The newest reading becomes the offset; returns it (None: no reading yet, nothing changed)."""
        if self.latest is None:
            return None
        self.offset = self.latest.copy()
        return self.offset

    def clear(self) -> None:
        """No offset (cleanup)."""
        self.offset = None
        self.latest = None
