"""The time the realtime leader samples its reference X_d(t) at (docs/stalls.md; no rclpy).

In realtime a gap in the leader's states longer than the plant's command watchdog means its arm was held
(its plant or this controller stalled, or the machine did): the plant applied its own hold, so the arm
stands where the gap began. Sampling X_d at the state's own time t_k would then ask for the pose X_d
has reached meanwhile, up to a stall's worth of trajectory away, and the task-space computed torque would
throw the arm at it (measured: 47 rad/s joint speeds after a 2 s stop, and a follower that diverged
following it). :class:`ReferenceClock` pauses X_d instead: the reference resumes where the arm was held.

Lockstep answers every state, so there are no gaps and the clock is t_k exactly.
"""

from __future__ import annotations

from hybrid_common.stamps import step_time

DEFAULT_PAUSE_AFTER_PERIODS = 10
"""The gap (in periods) after which the reference pauses: the plant's default ``command_timeout_periods``,
after which it holds the arm itself."""


class ReferenceClock:
    """t_k less every gap of more than ``pause_after_periods`` periods between two answered states.

    ``pause_after_periods`` 0: never pause (X_d(t_k), as the headless loop).
    """

    def __init__(self, period: float, pause_after_periods: int = DEFAULT_PAUSE_AFTER_PERIODS) -> None:
        if not period > 0:
            raise ValueError(f'period: expected a positive number [s], got {period!r}')
        if isinstance(pause_after_periods, bool) or not isinstance(pause_after_periods, int) or pause_after_periods < 0:
            raise ValueError(f'pause_after_periods: expected an integer >= 0, got {pause_after_periods!r}')
        self.period = period
        self.pause_after_periods = pause_after_periods
        self.last_k = -1
        self.paused_periods = 0  # total periods X_d was paused for
        self.pauses = 0  # gaps that paused it

    def time(self, k: int) -> float:
        """The reference time for the state of step ``k`` (steps in increasing order)."""
        gap = k - self.last_k
        if self.pause_after_periods and self.last_k >= 0 and gap > self.pause_after_periods:
            self.paused_periods += gap - 1  # X_d goes on from the step after the last one answered
            self.pauses += 1
        self.last_k = k
        return step_time(k - self.paused_periods, self.period)
