"""The follower controller's input synchroniser: buffering by step, pairing, watchdogs (no rclpy).

The node validates each message's content and hands the values to :class:`InputSynchroniser` with
the step its stamp names and the monotonic time of arrival; :meth:`InputSynchroniser.next_step`
then says which step to compute, with which inputs. Every drop is reported through the ``drop``
callback with its reason (:data:`hybrid_common.validation.DROP_REASONS`).

Lockstep: step k is computed once the leader state t_k (+ the leader acceleration t_k when it is
measured), the follower state t_k and the wrench t_k are all here; steps are computed once each, in
increasing order. Realtime: each follower state with its wrench (same stamp) is paired with the
newest complete leader data (the two plants' step counters are independent in realtime).

Staleness (``<input>_stale_periods`` of :class:`hybrid_follower.safety.SafetyParams`): realtime:
monotonic time since the newest sample of that input arrived; lockstep: steps, i.e. a follower state
newer than the input's newest stamp by more than that many steps has arrived. A stale input is
passed as None (the safety layer's fallbacks apply); in lockstep the pending older steps are then
abandoned (``unsynchronised``) and the newest follower state is answered. Inputs at or before a
computed step are forgotten; those never used count as ``unsynchronised``, and so does the oldest
sample of an input whose buffer is full (:data:`MAX_PENDING` steps).

Sensor transport delay n (``wrench_delay_steps``, the scenario's ``sensor.delay_steps``): the sensor
publishes on state t_k the reading measured at t_{k-n}, stamped t_{k-n}, and nothing for its first n
inputs. The wrench stamped t_j is therefore step j + n's, in both modes: buffered, ordered and watched
(staleness) as step j + n's, so a delayed reading is never stale for its delay; steps 0..n-1 get a
zero wrench (pre-filled, as the headless sensor's delay line returns zeros). The wrench age (status,
:attr:`StepInputs.wrench_age_s`) is state stamp minus wrench stamp, n T for a paired step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from hybrid_common.stamps import period_ns
from hybrid_common.validation import MessageError, StepReference, step_of

from hybrid_follower.safety import SafetyParams

MAX_PENDING = 100
"""Buffered steps per input before the oldest is dropped (``unsynchronised``)."""

INPUTS = ('leader', 'wrench', 'state')
"""The watched inputs: the leader's data, the wrench, the follower's own state."""


@dataclass(frozen=True)
class StepInputs:
    """What the controller computes step ``k`` from: the follower state, and the leader's (q_l, q̇_l, q̈_l)
    and the wrench (sensor frame), each None when stale; ``wrench_age_s``: t_k minus the wrench's stamp [s]
    (None without a wrench); ``leader_k``: the step of the leader data (None when stale; realtime pairs
    the newest, lockstep ``k``)."""

    k: int
    q: np.ndarray
    qd: np.ndarray
    leader: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    wrench: np.ndarray | None
    wrench_age_s: float | None = None
    leader_k: int | None = None


class InputSynchroniser:
    """Buffers the follower controller's inputs by step and decides which step to compute next."""

    def __init__(
        self,
        period: float,
        realtime: bool,
        measured_acceleration: bool,
        params: SafetyParams,
        drop: Callable[[str, str], None],
        max_pending: int = MAX_PENDING,
        wrench_delay_steps: int = 0,
    ) -> None:
        """``wrench_delay_steps``: n, the sensor's transport delay (module docstring)."""
        if isinstance(wrench_delay_steps, bool) or not 0 <= wrench_delay_steps < max_pending:
            raise ValueError(
                f'wrench_delay_steps: expected an integer 0..{max_pending - 1}, got {wrench_delay_steps!r}'
            )
        self.wrench_delay_steps = wrench_delay_steps
        self.period = period
        self.period_ns = period_ns(period)
        self.realtime = realtime
        self.measured_acceleration = measured_acceleration
        self.params = params
        self.max_pending = max_pending
        self._drop = drop
        self.last_k = -1  # last follower step computed
        self.last_leader_k = -1  # the leader step it used (= last_k in lockstep)
        self.state_stale = False  # realtime: the own state is overdue (set by check_own_state)
        self._leader: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._leader_acc: dict[int, np.ndarray] = {}
        self._follower: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # step -> (the stamp's step, the reading); steps 0..n-1: the delay line's zeros, stamped t_{k-n}
        self._wrench: dict[int, tuple[int, np.ndarray]] = {
            j: (j - wrench_delay_steps, np.zeros(6)) for j in range(wrench_delay_steps)
        }
        self._prefilled = set(range(wrench_delay_steps))  # never counted as unsynchronised when forgotten
        self._previous_leader: tuple[int, np.ndarray] | None = None
        # newest accepted sample per input: its step and the monotonic arrival time [ns]
        self._latest: dict[str, tuple[int, int] | None] = dict.fromkeys(INPUTS)
        self._first_state_at: int | None = None
        self._reference = StepReference(self.period_ns, realtime)

    # --- inputs ------------------------------------------------------------------------------
    def step_of(self, stamp_ns: int, what: str) -> int:
        """The step a stamp names (raises MessageError ``stamp_off_grid``)."""
        return step_of(stamp_ns, self.period_ns, what)

    def add_leader_state(self, k: int, q: np.ndarray, qd: np.ndarray, now_ns: int) -> None:
        """A validated leader state t_k (raises MessageError ``stamp_future`` / ``stamp_backwards``)."""
        self._check_order(k, 'leader joint_states', 'leader', now_ns, leader=True)
        self._reference.observe(k, now_ns)
        self._store(self._leader, k, (q, qd), 'leader state')
        if not self.measured_acceleration:  # q̈_l,k = (q̇_l,k - q̇_l,k-1) / T, zero for the first state
            prev = self._previous_leader
            acc = (
                (qd - prev[1]) / ((k - prev[0]) * self.period)
                if prev is not None and k > prev[0]
                else np.zeros(len(qd))
            )
            self._previous_leader = (k, qd)
            self._store(self._leader_acc, k, acc, 'leader acceleration')
        self._leader_complete(k, now_ns)

    def add_leader_acceleration(self, k: int, acc: np.ndarray, now_ns: int) -> None:
        """The leader plant's measured q̈_l at t_k (``joint_state_full``)."""
        self._check_order(k, 'leader joint_state_full', 'leader', now_ns, leader=True)
        self._reference.observe(k, now_ns)
        self._store(self._leader_acc, k, acc, 'leader acceleration')
        self._leader_complete(k, now_ns)

    def add_follower_state(self, k: int, q: np.ndarray, qd: np.ndarray, now_ns: int) -> bool:
        """The follower's own state t_k; True when it ends a stale period of the own state."""
        self._check_order(k, 'follower joint_states', 'state', now_ns)
        self._reference.observe(k, now_ns)
        self._store(self._follower, k, (q, qd), 'follower state')
        self._mark('state', k, now_ns)
        if self._first_state_at is None:
            self._first_state_at = now_ns
        recovered, self.state_stale = self.state_stale, False
        return recovered

    def add_wrench(self, k: int, wrench: np.ndarray, now_ns: int) -> None:
        """The wrist sensor's reading stamped t_k (sensor frame): step k + n's (n the delay)."""
        step = k + self.wrench_delay_steps
        self._check_order(step, 'wrench', 'wrench', now_ns)
        self._reference.observe(step, now_ns)
        self._store(self._wrench, step, (k, wrench), 'wrench')
        self._mark('wrench', step, now_ns)

    def _check_order(self, k: int, what: str, alive: str, now_ns: int, leader: bool = False) -> None:
        """``stamp_future`` / ``stamp_backwards``. A sample that is only late still proves its input alive
        (``alive``): the watchdog must not keep an input stale because its samples arrive just after the
        step they belong to was computed without them."""
        ns = k * self.period_ns
        self._reference.check_future(k, now_ns, self.params.max_lead_periods, what)
        try:
            step_of(
                ns,
                self.period_ns,
                what,
                last=self.last_leader_k if leader else self.last_k,
                allow_equal=leader and self.realtime,
            )
        except MessageError:
            self._mark(alive, k, now_ns)
            raise

    def _store(self, buffer: dict, k: int, value: object, what: str) -> None:
        buffer[k] = value
        if len(buffer) > self.max_pending:
            oldest = min(buffer)
            del buffer[oldest]
            self._forget(oldest, buffer, f'{what} for step {oldest} never synchronised (buffer full)')

    def _forget(self, j: int, buffer: dict, detail: str) -> None:
        """Count a sample removed unused (``unsynchronised``), except the pre-filled zero wrenches."""
        if buffer is self._wrench and j in self._prefilled:
            self._prefilled.discard(j)
            return
        self._drop('unsynchronised', detail)

    def _mark(self, name: str, k: int, now_ns: int) -> None:
        latest = self._latest[name]
        if latest is None or k >= latest[0]:
            self._latest[name] = (k, now_ns)

    def _leader_complete(self, k: int, now_ns: int) -> None:
        if k in self._leader and k in self._leader_acc:
            self._mark('leader', k, now_ns)

    # --- watchdogs ---------------------------------------------------------------------------
    def stale(self, name: str, now_ns: int, k_ref: int) -> bool:
        """Is input ``name`` ('leader' | 'wrench') stale for a step at ``k_ref``? (see the module docstring)"""
        periods = self.params.leader_stale_periods if name == 'leader' else self.params.wrench_stale_periods
        latest = self._latest[name]
        if self.realtime:
            if latest is None:  # none yet: overdue counting from the first own state
                if self._first_state_at is None:
                    return False
                since = self._first_state_at
            else:
                since = latest[1]
            return now_ns - since > periods * self.period_ns
        return k_ref - (-1 if latest is None else latest[0]) > periods

    def check_own_state(self, now_ns: int) -> bool:
        """Realtime watchdog: is the own state older than ``state_stale_periods``? Sets :attr:`state_stale`
        (cleared by the next follower state). False before the first own state."""
        own = self._latest['state']
        if own is None or now_ns - own[1] <= self.params.state_stale_periods * self.period_ns:
            return False
        self.state_stale = True
        return True

    def newest_step(self, name: str) -> int | None:
        """The step of the newest accepted sample of input ``name`` (None before the first)."""
        latest = self._latest[name]
        return None if latest is None else latest[0]

    def age(self, name: str, k: int) -> float:
        """t_k minus the stamp of the newest sample of input ``name`` [s] (NaN before the first; the wrench's
        includes the delay n T, its pre-filled zeros are no samples)."""
        latest = self._latest[name]
        if latest is None:
            return math.nan
        delay = self.wrench_delay_steps if name == 'wrench' else 0
        return (k - latest[0] + delay) * self.period

    # --- pairing -----------------------------------------------------------------------------
    def next_step(self, now_ns: int) -> StepInputs | None:
        """The next step to compute with its inputs, or None while waiting. Taking a step marks it
        computed and forgets the inputs at or before it."""
        choice = self._realtime_choice(now_ns) if self.realtime else self._lockstep_choice(now_ns)
        return None if choice is None else self._take(*choice)

    def _pending(self) -> list[int]:
        return sorted(k for k in self._follower if k > self.last_k)

    def _realtime_choice(self, now_ns: int) -> tuple[int, int | None, tuple[int, np.ndarray] | None] | None:
        pending = self._pending()
        if not pending:
            return None
        paired = [k for k in pending if k in self._wrench]
        if paired:
            k = paired[-1]
            wrench: tuple[int, np.ndarray] | None = self._wrench[k]
        elif self.stale('wrench', now_ns, pending[-1]):
            k, wrench = pending[-1], None
        else:
            return None
        complete = [j for j in self._leader if j in self._leader_acc]
        if self.stale('leader', now_ns, k):
            return k, None, wrench
        if complete:
            return k, max(complete), wrench
        return None  # the first leader sample is not here yet (and not overdue)

    def _lockstep_choice(self, now_ns: int) -> tuple[int, int | None, tuple[int, np.ndarray] | None] | None:
        while pending := self._pending():
            k = pending[0]
            has_leader = k in self._leader and k in self._leader_acc
            has_wrench = k in self._wrench
            if not (has_leader and has_wrench):
                k_new = pending[-1]
                if (not has_leader and not self.stale('leader', now_ns, k_new)) or (
                    not has_wrench and not self.stale('wrench', now_ns, k_new)
                ):
                    return None  # waiting: the normal lockstep case
                if k < k_new:  # superseded by newer follower states: answer the newest one
                    self._abandon(k_new)
                    continue
            return k, k if has_leader else None, self._wrench.get(k)
        return None

    def _take(self, k: int, kl: int | None, stamped_wrench: tuple[int, np.ndarray] | None) -> StepInputs:
        q, qd = self._follower[k]
        leader = None
        if kl is not None:
            ql, qdl = self._leader[kl]
            leader = (ql, qdl, self._leader_acc[kl])
            self.last_leader_k = kl
        self.last_k = k
        self._purge(k, kl)
        if stamped_wrench is None:
            return StepInputs(k, q, qd, leader, None, None, kl)
        stamp_k, wrench = stamped_wrench
        return StepInputs(k, q, qd, leader, wrench, (k - stamp_k) * self.period, kl)  # age: state - wrench stamp

    def _abandon(self, k_new: int) -> None:
        for j in [j for j in self._follower if j < k_new]:
            del self._follower[j]
            self._drop(
                'unsynchronised',
                f'follower state for step {j} abandoned: its inputs are stale and step {k_new} is newer',
            )
        self.last_k = k_new - 1
        for buffer in (self._wrench, self._leader, self._leader_acc):
            for j in [j for j in buffer if j < k_new]:
                del buffer[j]
                self._forget(j, buffer, f'input for step {j} abandoned (step {k_new} is newer)')

    def _purge(self, k: int, kl: int | None) -> None:
        """Forget the inputs at or before the computed step; unused ones count as dropped.

        Realtime keeps the newest leader sample (it may serve the next follower step too) and does not
        count superseded leader samples: the two plants tick independently, so skipping one is normal.
        """
        buffers: tuple[dict[int, Any], ...] = (self._follower, self._wrench)
        for buffer in buffers:
            for j in [j for j in buffer if j <= k]:
                if j != k:
                    self._forget(j, buffer, f'follower input for step {j} never synchronised (step {k} computed)')
                self._prefilled.discard(j)
                del buffer[j]
        if kl is None:
            return
        for buffer in (self._leader, self._leader_acc):
            for j in [j for j in buffer if j <= kl]:
                if self.realtime:
                    if j < kl:
                        del buffer[j]
                    continue
                if j != kl:
                    self._drop('unsynchronised', f'leader input for step {j} never synchronised (step {kl} computed)')
                del buffer[j]


@dataclass(frozen=True)
class Gap:
    """A jump in the steps a controller computes: ``what`` jumped (``steps``: its own; ``leader steps``: the
    leader data paired with them) from ``before`` to ``now``, at step ``k``."""

    what: str
    before: int
    now: int
    k: int


class StallGaps:
    """When to resynchronize with the leader after a stall (realtime; lockstep never jumps).

    A jump of more than ``max_gap`` periods in the steps computed (this node or its plant stalled) or in the
    leader data paired with them (a follower state from before a stall paired with the newest leader data)
    is a stall. Once per stall: the node's own gap and the leader's often show one step apart (its first fresh
    leader sample comes after the first step it computes on resuming), so a jump within ``max_gap`` steps of
    the last one reported belongs to the same stall and is not reported again.
    """

    def __init__(self, max_gap: int) -> None:
        if max_gap < 0:
            raise ValueError(f'max_gap: expected an integer >= 0, got {max_gap}')
        self.max_gap = max_gap
        self._computed_k = -1  # the last step computed
        self._leader_k = -1  # the step of the leader data it used
        self._reported_k = -1  # the step the last reported gap was seen at

    def observe(self, k: int, leader_k: int | None) -> Gap | None:
        """Step ``k`` is computed with the leader data of step ``leader_k`` (None: stale); the gap it ends
        if that starts a resynchronization, else None."""
        gaps = []
        if self._computed_k >= 0:
            gaps.append(('steps', self._computed_k, k))
        if leader_k is not None and self._leader_k >= 0:
            gaps.append(('leader steps', self._leader_k, leader_k))
        self._computed_k = k
        if leader_k is not None:
            self._leader_k = leader_k
        for what, before, now in gaps:
            if now - before > self.max_gap:
                if self._reported_k >= 0 and k - self._reported_k <= self.max_gap:
                    return None  # the same stall, seen from its other side
                self._reported_k = k
                return Gap(what, before, now, k)
        return None
