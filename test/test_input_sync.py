"""The follower's input synchroniser (hybrid_follower.input_sync) without ROS: pairing, order, watchdogs, drops."""

import math

import numpy as np
import pytest
from hybrid_common.validation import MessageError
from hybrid_follower.input_sync import Gap, InputSynchroniser, StallGaps
from hybrid_follower.safety import SafetyParams

T = 0.01
T_NS = 10_000_000


def vec(x):
    return np.full(6, float(x))


class Sync:
    """An InputSynchroniser with its drops recorded and a monotonic clock the test moves."""

    def __init__(self, realtime=False, measured=True, **params):
        self.drops: list[str] = []
        self.now = 1_000_000_000
        self.sync = InputSynchroniser(
            T,
            realtime,
            measured,
            SafetyParams(**params),
            lambda reason, _detail: self.drops.append(reason),
            max_pending=5,
        )

    def step(self, k, leader=True, wrench=True, follower=True):
        s = self.sync
        if leader:
            s.add_leader_state(k, vec(k), vec(10 + k), self.now)
            if s.measured_acceleration:
                s.add_leader_acceleration(k, vec(20 + k), self.now)
        if wrench:
            s.add_wrench(k, vec(30 + k), self.now)
        if follower:
            s.add_follower_state(k, vec(40 + k), vec(50 + k), self.now)

    def next(self):
        return self.sync.next_step(self.now)


def test_lockstep_waits_for_every_input_of_the_step_in_any_order():
    t = Sync()
    s = t.sync
    s.add_follower_state(0, vec(40), vec(50), t.now)
    assert t.next() is None
    s.add_wrench(0, vec(30), t.now)
    s.add_leader_state(0, vec(0), vec(10), t.now)
    assert t.next() is None  # q̈_l (measured) missing
    s.add_leader_acceleration(0, vec(20), t.now)
    step = t.next()
    assert step.k == 0 and s.last_k == 0 and t.next() is None
    np.testing.assert_array_equal(step.q, vec(40))
    np.testing.assert_array_equal(step.qd, vec(50))
    assert [a[0] for a in step.leader] == [0.0, 10.0, 20.0]
    np.testing.assert_array_equal(step.wrench, vec(30))
    assert t.drops == []


def test_lockstep_steps_once_each_in_increasing_order():
    t = Sync()
    t.step(1, follower=False)
    t.step(0)
    t.sync.add_follower_state(1, vec(41), vec(51), t.now)
    assert [t.next().k, t.next().k, t.next()] == [0, 1, None]


def test_estimated_leader_acceleration_is_the_backward_difference():
    t = Sync(measured=False)
    t.step(0)
    t.step(2)  # one state missed: divided by 2 T
    first, second = t.next(), t.next()
    np.testing.assert_array_equal(first.leader[2], np.zeros(6))
    np.testing.assert_allclose(second.leader[2], (vec(12) - vec(10)) / (2 * T))


def test_order_checks_and_a_late_sample_still_proves_its_input_alive():
    t = Sync(max_lead_periods=10)
    t.step(0)
    t.next()
    with pytest.raises(MessageError) as exc:
        t.sync.add_follower_state(0, vec(0), vec(0), t.now)
    assert exc.value.reason == 'stamp_backwards'
    with pytest.raises(MessageError) as exc:
        t.sync.add_wrench(11, vec(0), t.now)  # more than 10 steps ahead of the newest accepted step 0
    assert exc.value.reason == 'stamp_future'
    with pytest.raises(MessageError) as exc:
        t.sync.add_leader_state(0, vec(0), vec(0), t.now)  # lockstep: the leader step already used
    assert exc.value.reason == 'stamp_backwards'
    with pytest.raises(MessageError) as exc:
        t.sync.step_of(T_NS + 1, 'wrench')
    assert exc.value.reason == 'stamp_off_grid'
    assert t.sync.step_of(7 * T_NS, 'wrench') == 7
    assert t.sync.newest_step('leader') == 0


def test_realtime_accepts_the_same_leader_sample_for_two_follower_steps():
    t = Sync(realtime=True)
    t.step(0)
    assert t.next().leader is not None
    t.sync.add_leader_state(0, vec(0), vec(10), t.now)  # equal stamp: allowed in realtime
    t.step(1, leader=False)
    step = t.next()
    assert step.k == 1 and step.leader[0][0] == 0.0  # the newest complete leader data (kept after step 0)
    assert step.leader_k == 0  # ... and its step, which the node's resynchronization watches
    assert t.drops == []


def test_leader_k_is_the_paired_leader_step_and_none_without_leader_data():
    t = Sync(realtime=True)
    t.step(0)
    assert t.next().leader_k == 0
    t.sync.add_leader_state(5, vec(5), vec(15), t.now)
    t.sync.add_leader_acceleration(5, vec(25), t.now)
    t.step(1, leader=False)
    assert t.next().leader_k == 5  # realtime: the newest complete leader data, whatever its step
    lock = Sync()
    lock.step(0)
    assert lock.next().leader_k == 0


def test_lockstep_stale_leader_abandons_the_older_steps_and_answers_the_newest():
    t = Sync(leader_stale_periods=3)
    t.step(0)
    t.next()
    for k in (1, 2, 3):
        t.step(k, leader=False)
        assert t.next() is None  # not stale yet: waiting is the normal lockstep case
    t.step(4, leader=False)  # 4 - 0 > 3: stale
    step = t.next()
    assert step.k == 4 and step.leader is None
    np.testing.assert_array_equal(step.wrench, vec(34))
    assert t.drops == ['unsynchronised'] * 6  # follower states 1-3 and wrenches 1-3
    assert t.sync.age('leader', 4) == pytest.approx(4 * T)


def test_a_full_buffer_drops_its_oldest_sample():
    t = Sync()
    for k in range(6):  # max_pending = 5
        t.sync.add_wrench(k, vec(k), t.now)
    assert t.drops == ['unsynchronised']
    t.step(0, wrench=False)
    assert t.next() is None  # the wrench of step 0 was the one dropped


def test_unused_inputs_at_or_before_a_computed_step_count_as_unsynchronised():
    t = Sync()
    t.step(0, follower=False)  # the follower state of step 0 never comes
    t.step(1)
    assert t.next().k == 1 and t.next() is None
    assert t.drops == ['unsynchronised'] * 3  # step 0's wrench, leader state and leader acceleration
    with pytest.raises(MessageError) as exc:
        t.sync.add_follower_state(0, vec(0), vec(0), t.now)  # too late now
    assert exc.value.reason == 'stamp_backwards'


def test_realtime_watchdogs_measure_monotonic_time():
    t = Sync(realtime=True, leader_stale_periods=3, wrench_stale_periods=3, state_stale_periods=3)
    assert not t.sync.check_own_state(t.now)  # nothing yet
    t.step(0)
    t.next()
    t.now += 3 * T_NS
    assert not t.sync.stale('leader', t.now, 1) and not t.sync.check_own_state(t.now)
    t.now += 1
    assert t.sync.stale('leader', t.now, 1) and t.sync.stale('wrench', t.now, 1)
    assert t.sync.check_own_state(t.now) and t.sync.state_stale
    t.step(1, leader=False, wrench=False)  # the own state returns, the others stay silent
    assert not t.sync.state_stale
    step = t.next()
    assert step.k == 1 and step.leader is None and step.wrench is None
    assert math.isnan(Sync().sync.age('wrench', 5))


# --- StallGaps: when a stall ends, to resynchronize ------------------------------------------------


def _walk(gaps: StallGaps, steps: list[tuple[int, int | None]]) -> list[Gap]:
    return [g for k, leader_k in steps if (g := gaps.observe(k, leader_k)) is not None]


def test_no_gap_in_steady_steps_nor_within_the_bound():
    """Every step, or a jump of exactly max_gap periods (own or leader), is no stall; stale leader data
    (None) neither."""
    steady = [(k, k) for k in range(50)]
    assert _walk(StallGaps(10), steady) == []
    assert _walk(StallGaps(10), [(0, 0), (10, 10), (20, None), (21, 20)]) == []


def test_own_gap_and_the_leader_gap_one_step_later_are_one_stall():
    """The node stalled from step 10 to 210: its first step after the stall is paired with a leader sample
    from before it (queued), the next one with a fresh sample: two jumps, one resynchronization."""
    gaps = StallGaps(10)
    got = _walk(gaps, [*((k, k) for k in range(11)), (210, 11), (211, 209), (212, 210)])
    assert got == [Gap('steps', 10, 210, 210)]


def test_a_leader_gap_alone_and_a_later_stall_are_each_reported():
    """The leader's plant stalled (its data 150 steps behind, then fresh): one stall; a second stall more
    than max_gap steps later is reported again."""
    gaps = StallGaps(10)
    first = [*((k, k) for k in range(100)), *((k, 99) for k in range(100, 250)), (250, 249)]
    second = [*((k, k) for k in range(251, 300)), (500, 499)]
    assert _walk(gaps, first) == [Gap('leader steps', 99, 249, 250)]
    assert _walk(gaps, second) == [Gap('steps', 299, 500, 500)]


def test_stall_gaps_refuse_a_negative_bound():
    with pytest.raises(ValueError, match='max_gap'):
        StallGaps(-1)
