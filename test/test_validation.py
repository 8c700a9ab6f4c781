"""The message validators (hybrid_common.validation): unit cases and hypothesis fuzzing. No rclpy."""

import math

import numpy as np
import pytest
from hybrid_common.validation import (
    DROP_REASONS,
    REANCHOR_STREAK,
    MessageError,
    StepReference,
    check_frame,
    joint_order,
    joint_vectors,
    stamp_ns,
    step_of,
    target_force,
    vector,
    wrench,
)
from hypothesis import given, settings
from hypothesis import strategies as st

NAMES = [f'follower_joint_{i}' for i in range(1, 7)]
PERIOD_NS = 10_000_000
FUZZ = settings(max_examples=300, deadline=None, derandomize=True)  # randomized 5000-example campaign run once


def reason_of(fn, *args, **kwargs):
    with pytest.raises(MessageError) as info:
        fn(*args, **kwargs)
    assert info.value.reason in DROP_REASONS
    return info.value.reason


# --- unit cases -------------------------------------------------------------------------------


def test_vector_reasons():
    np.testing.assert_array_equal(vector([1, 2, 3], 3), [1.0, 2.0, 3.0])
    assert reason_of(vector, [], 6) == 'empty'
    assert reason_of(vector, [1.0] * 5, 6) == 'length'
    assert reason_of(vector, [[1.0] * 6], 6) == 'length'
    assert reason_of(vector, [1.0, math.nan, 0, 0, 0, 0], 6) == 'non_finite'
    assert reason_of(vector, [1.0, math.inf, 0, 0, 0, 0], 6) == 'non_finite'
    assert reason_of(vector, ['a'] * 6, 6) == 'non_finite'


def test_joint_names_reordered_unknown_rejected():
    assert joint_order([], NAMES) is None
    assert joint_order(NAMES, NAMES) is None
    shuffled = [NAMES[i] for i in (5, 0, 4, 1, 3, 2)]
    values = np.array([6.0, 1.0, 5.0, 2.0, 4.0, 3.0])
    out = joint_vectors(shuffled, {'position': values}, NAMES)['position']
    np.testing.assert_array_equal(out, [1, 2, 3, 4, 5, 6])
    assert reason_of(joint_order, [*NAMES[:5], 'elbow'], NAMES) == 'names'
    assert reason_of(joint_order, NAMES[:5], NAMES) == 'names'
    assert reason_of(joint_order, [*NAMES[:5], NAMES[0]], NAMES) == 'names'
    assert reason_of(joint_order, [*NAMES, 'extra'], NAMES) == 'names'
    # names fine but a field too short: the field's reason
    assert reason_of(joint_vectors, NAMES, {'velocity': [0.0] * 5}, NAMES) == 'length'


def test_stamps():
    assert stamp_ns(1, 5) == 1_000_000_005
    assert reason_of(stamp_ns, -1, 0) == 'stamp_off_grid'
    assert reason_of(stamp_ns, 0, 1_000_000_000) == 'stamp_off_grid'
    assert step_of(30_000_000, PERIOD_NS) == 3
    assert reason_of(step_of, 30_000_001, PERIOD_NS) == 'stamp_off_grid'
    assert reason_of(step_of, 30_000_000, PERIOD_NS, last=3) == 'stamp_backwards'
    assert step_of(30_000_000, PERIOD_NS, last=3, allow_equal=True) == 3
    assert reason_of(step_of, 20_000_000, PERIOD_NS, last=3) == 'stamp_backwards'
    assert reason_of(step_of, 150_000_000, PERIOD_NS, reference=4, max_lead=10) == 'stamp_future'
    assert step_of(140_000_000, PERIOD_NS, reference=4, max_lead=10) == 14


def test_step_reference_lockstep_and_realtime():
    lock = StepReference(PERIOD_NS, realtime=False)
    assert lock.current() is None
    lock.observe(5)
    lock.observe(3)  # never moves back
    assert lock.current(10**12) == 5
    rt = StepReference(PERIOD_NS, realtime=True)
    rt.observe(5, now_ns=1_000)
    assert rt.current(1_000 + 3 * PERIOD_NS) == 8  # extrapolated on the wall clock
    rt.observe(7, now_ns=1_000 + 3 * PERIOD_NS)  # behind the estimate: the anchor stays
    assert rt.current(1_000 + 3 * PERIOD_NS) == 8


def test_a_late_anchor_is_corrected_by_an_honest_stream_but_not_by_stray_future_stamps():
    """The first accepted state arrived 20 periods late; the honest states after it all look 20 ahead."""
    rt = StepReference(PERIOD_NS, realtime=True)
    rt.observe(0, now_ns=20 * PERIOD_NS)  # step 0, seen at t_20
    rejected = []
    for k in range(21, 21 + REANCHOR_STREAK + 3):  # then every state on time
        try:
            rt.check_future(k, k * PERIOD_NS, max_lead=10)
        except MessageError as exc:
            rejected.append((k, exc.reason))
        else:
            rt.observe(k, k * PERIOD_NS)
    assert rejected == [(k, 'stamp_future') for k in range(21, 21 + REANCHOR_STREAK - 1)]
    assert rt.reanchors == 1 and rt.current(30 * PERIOD_NS) == 30
    honest = StepReference(PERIOD_NS, realtime=True)
    honest.observe(0, now_ns=0)
    for k in range(1, 100):  # an honest stream with a forged future stamp after each state
        honest.check_future(k, k * PERIOD_NS, max_lead=10)
        honest.observe(k, k * PERIOD_NS)
        assert reason_of(honest.check_future, k + 100_000, k * PERIOD_NS, 10) == 'stamp_future'
    assert honest.reanchors == 0 and honest.current(99 * PERIOD_NS) == 99
    lock = StepReference(PERIOD_NS, realtime=False)  # lockstep never re-anchors
    lock.observe(0)
    for _ in range(2 * REANCHOR_STREAK):
        assert reason_of(lock.check_future, 50, 0, 10) == 'stamp_future'


def test_frames_and_wrench():
    assert check_frame('follower_ft_sensor', 'follower_ft_sensor') == 'follower_ft_sensor'
    assert reason_of(wrench, [0.0] * 6, 'world', 'follower_ft_sensor') == 'frame'
    assert reason_of(wrench, [0.0, 0, 0, 0, math.nan, 0], 'follower_ft_sensor', 'follower_ft_sensor') == 'non_finite'
    assert target_force([math.nan] * 3 + [0.0] * 3, '', ('', 'world')) is None
    np.testing.assert_array_equal(target_force([1.0, 2, 3, 0, 0, 0], 'world', ('', 'world')), [1, 2, 3])
    assert reason_of(target_force, [1.0, math.nan, 3, 0, 0, 0], 'world', ('', 'world')) == 'non_finite'
    assert reason_of(target_force, [1.0] * 6, 'base_link', ('', 'world')) == 'frame'


# --- fuzzing ----------------------------------------------------------------------------------

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
any_values = st.one_of(
    st.lists(floats, max_size=9),
    st.lists(st.one_of(floats, st.integers(-(10**30), 10**30), st.text(max_size=3), st.none()), max_size=8),
    st.lists(st.lists(floats, max_size=3), max_size=4),
    st.just([]),
)


@FUZZ
@given(any_values, st.integers(1, 8))
def test_fuzz_vector_returns_clean_or_raises_reason(values, length):
    try:
        out = vector(values, length)
    except MessageError as exc:
        assert exc.reason in DROP_REASONS
        assert str(exc)
    else:
        assert out.shape == (length,) and out.dtype == np.float64 and np.all(np.isfinite(out))


name_lists = st.one_of(
    st.permutations(NAMES),
    st.lists(st.sampled_from([*NAMES, 'elbow', '', 'follower_joint_7']), max_size=8),
    st.just([]),
)


@FUZZ
@given(name_lists, st.lists(st.floats(-1e3, 1e3), min_size=0, max_size=8))
def test_fuzz_joint_state_reorders_by_name_or_rejects(names, values):
    try:
        out = joint_vectors(names, {'position': values}, NAMES)['position']
    except MessageError as exc:
        assert exc.reason in ('names', 'length', 'empty')
        if exc.reason == 'names':
            assert sorted(names) != sorted(NAMES)
        return
    assert out.shape == (6,)
    if names:
        assert sorted(names) == sorted(NAMES)
        for i, name in enumerate(NAMES):  # the value follows its name
            assert out[i] == values[list(names).index(name)]
    else:
        np.testing.assert_array_equal(out, values)


@FUZZ
@given(
    st.integers(-(10**12), 10**12),
    st.integers(-5, 10**4),
    st.integers(-1, 10**4),
    st.booleans(),
    st.one_of(st.none(), st.integers(0, 10**4)),
    st.integers(1, 20),
)
def test_fuzz_step_of(ns, _unused, last, allow_equal, reference, max_lead):
    try:
        k = step_of(ns, PERIOD_NS, last=last, allow_equal=allow_equal, reference=reference, max_lead=max_lead)
    except MessageError as exc:
        assert exc.reason in ('stamp_off_grid', 'stamp_backwards', 'stamp_future')
        if exc.reason == 'stamp_off_grid':
            assert ns < 0 or ns % PERIOD_NS
        return
    assert ns >= 0 and ns == k * PERIOD_NS
    assert k > last or (allow_equal and k == last)
    assert reference is None or k <= reference + max_lead


@FUZZ
@given(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1))
def test_fuzz_stamp_ns(sec, nanosec):
    try:
        ns = stamp_ns(sec, nanosec)
    except MessageError as exc:
        assert exc.reason == 'stamp_off_grid'
        assert nanosec >= 10**9 or sec < 0
    else:
        assert ns >= 0 and ns == sec * 10**9 + nanosec


@FUZZ
@given(st.lists(floats, min_size=0, max_size=7), st.sampled_from(['', 'world', 'follower_ft_sensor', 'tool0']))
def test_fuzz_wrench_and_target(values, frame):
    try:
        w = wrench(values, frame, 'follower_ft_sensor')
    except MessageError as exc:
        assert exc.reason in ('frame', 'length', 'empty', 'non_finite')
    else:
        assert frame == 'follower_ft_sensor' and w.shape == (6,) and np.all(np.isfinite(w))
    try:
        f = target_force(values, frame, ('', 'world'))
    except MessageError as exc:
        assert exc.reason in ('frame', 'length', 'empty', 'non_finite')
    else:
        assert frame in ('', 'world') and len(values) == 6
        assert f is None or (f.shape == (3,) and np.all(np.isfinite(f)))
