"""Validation of incoming graph messages as pure functions: plain values in, clean numpy out (no rclpy).

Every subscriber of the graph passes what it received through these functions before using it.
Inputs are what a message holds, as plain Python/numpy values: ``float64[]`` fields as sequences or
arrays, joint names as a sequence of strings, stamps as integer nanoseconds (``sec * 1e9 + nanosec``,
see :func:`stamp_ns`), frame ids as strings. A check either returns the cleaned value or raises
:class:`MessageError` whose ``reason`` is one of :data:`DROP_REASONS` (what the nodes count per
reason and report by name, ``dropped_<reason>`` on ``/diagnostics``) and whose text says what was
wrong and what was expected.

Reasons (in the stable order in which the counters are kept and reported)

=====================  ========================================================================
``length``             an array has the wrong number of values (or a trajectory > 1 point)
``empty``              a required array (or the trajectory's point list) is empty
``non_finite``         NaN or ±inf, or not numbers at all
``names``              a joint name list that is not a permutation of the expected names
                       (unknown, missing or duplicate names). A *reordered* list is fine: the
                       values are reordered by name. An empty list means "in the expected order".
``stamp_off_grid``     a stamp that is negative, has nanosec >= 1e9, or is not a multiple of
                       the control period
``stamp_backwards``    a stamp not newer than the last one used from that input (late, repeated
                       or going backwards)
``stamp_future``       a stamp more than ``max_lead`` control periods ahead of the receiver's
                       estimate of the current step (:class:`StepReference`)
``frame``              a wrench whose ``header.frame_id`` is not the expected frame
``unsynchronised``     (used by the nodes, not raised here) a valid sample that was never paired
                       with the other inputs of its step (superseded or pushed out of a buffer)
=====================  ========================================================================
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from typing import Any

import numpy as np

DROP_REASONS: tuple[str, ...] = (
    'length',
    'empty',
    'non_finite',
    'names',
    'stamp_off_grid',
    'stamp_backwards',
    'stamp_future',
    'frame',
    'unsynchronised',
)
"""Why a message was dropped; every :class:`MessageError` carries one of these."""

NANOSEC_PER_SEC = 1_000_000_000


class MessageError(ValueError):
    """An incoming message is malformed or out of order; ``reason`` is one of :data:`DROP_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        if reason not in DROP_REASONS:
            raise ValueError(f'unknown drop reason {reason!r}')
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


def all_finite(*arrays: np.ndarray) -> bool:
    """Every entry of every (small) array is finite; per-step cheap (no numpy reduction machinery)."""
    isfinite = math.isfinite
    return all(all(map(isfinite, a.ravel().tolist())) for a in arrays)


def new_counts() -> dict[str, int]:
    """A zeroed per-reason counter (insertion order = :data:`DROP_REASONS`)."""
    return dict.fromkeys(DROP_REASONS, 0)


# --- arrays ------------------------------------------------------------------------------------


def vector(values: Any, length: int, what: str = 'vector') -> np.ndarray:
    """``values`` as a float64 array of exactly ``length`` finite numbers (a new array).

    Raises ``empty`` (no values), ``length`` (other count or not one-dimensional) or
    ``non_finite`` (NaN, inf, or not numbers).
    """
    try:
        out = np.array(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise MessageError('non_finite', f'{what}: expected {length} numbers, got {_short(values)}') from None
    if out.ndim != 1:
        raise MessageError('length', f'{what}: expected a flat list of {length} numbers, got shape {out.shape}')
    if out.size == 0:
        raise MessageError('empty', f'{what}: empty, expected {length} values')
    if out.size != length:
        raise MessageError('length', f'{what}: expected {length} values, got {out.size}')
    if not np.isfinite(out).all():
        bad = [i for i, x in enumerate(out) if not math.isfinite(x)]
        raise MessageError('non_finite', f'{what}: non-finite value at index {bad}')
    return out


def _short(values: Any, limit: int = 80) -> str:
    text = repr(values)
    return text if len(text) <= limit else text[:limit] + '...'


# --- joint names -------------------------------------------------------------------------------


def joint_order(names: Sequence[str], expected: Sequence[str], what: str = 'joint names') -> np.ndarray | None:
    """Index array ``idx`` with ``values[idx]`` in the ``expected`` order, or None if already in order.

    An empty ``names`` means "in the expected order". Otherwise ``names`` must be a permutation of
    ``expected`` (reason ``names`` for unknown, missing or duplicate names).
    """
    names = list(names)
    expected = list(expected)
    if not names or names == expected:
        return None
    if not all(isinstance(n, str) for n in names):
        raise MessageError('names', f'{what}: expected strings, got {_short(names)}')
    unknown = [n for n in names if n not in expected]
    if unknown:
        raise MessageError('names', f'{what}: unknown joint {unknown[0]!r} (expected {expected})')
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise MessageError('names', f'{what}: joint {dup!r} listed twice')
    if len(names) != len(expected):
        missing = [n for n in expected if n not in names]
        raise MessageError('names', f'{what}: missing joint {missing[0]!r} (expected {expected})')
    index = {n: i for i, n in enumerate(names)}
    return np.array([index[n] for n in expected], dtype=np.intp)


def joint_vectors(
    names: Sequence[str], fields: Mapping[str, Any], expected: Sequence[str], what: str = 'joint state'
) -> dict[str, np.ndarray]:
    """Validate the named per-joint ``fields`` (e.g. position, velocity) and reorder them by name.

    Returns ``{field: array in the expected joint order}``. Every field must hold ``len(expected)``
    finite values; see :func:`vector` and :func:`joint_order` for the reasons.
    """
    order = joint_order(names, expected, f'{what}.name')
    out = {}
    for field, values in fields.items():
        v = vector(values, len(expected), f'{what}.{field}')
        out[field] = v if order is None else v[order]
    return out


# --- stamps ------------------------------------------------------------------------------------


def stamp_ns(sec: int, nanosec: int) -> int:
    """``builtin_interfaces/Time`` as integer nanoseconds; ``stamp_off_grid`` if negative or nanosec >= 1e9."""
    sec, nanosec = int(sec), int(nanosec)
    if not 0 <= nanosec < NANOSEC_PER_SEC:
        raise MessageError('stamp_off_grid', f'stamp nanosec {nanosec} outside [0, 1e9)')
    ns = sec * NANOSEC_PER_SEC + nanosec
    if ns < 0:
        raise MessageError('stamp_off_grid', f'negative stamp {ns} ns')
    return ns


def step_of(
    ns: int,
    period_ns: int,
    what: str = 'stamp',
    *,
    last: int | None = None,
    allow_equal: bool = False,
    reference: int | None = None,
    max_lead: int | None = None,
) -> int:
    """The control step ``k`` a stamp names (``ns = k * period_ns``), checked for order.

    * ``stamp_off_grid``: negative or not a multiple of ``period_ns``;
    * ``stamp_backwards``: ``k < last``, or ``k == last`` unless ``allow_equal``;
    * ``stamp_future``: ``k > reference + max_lead`` (skipped when either is None).
    """
    if period_ns < 1:
        raise ValueError(f'period_ns must be >= 1, got {period_ns}')
    if ns < 0:
        raise MessageError('stamp_off_grid', f'{what}: negative stamp {ns} ns')
    k, rem = divmod(int(ns), int(period_ns))
    if rem:
        raise MessageError(
            'stamp_off_grid', f'{what}: stamp {ns} ns is not a multiple of the control period ({period_ns} ns)'
        )
    if last is not None and (k < last or (k == last and not allow_equal)):
        raise MessageError('stamp_backwards', f'{what}: step {k} is not newer than step {last} already used')
    if reference is not None and max_lead is not None and k > reference + max_lead:
        raise MessageError(
            'stamp_future', f'{what}: step {k} is more than {max_lead} periods ahead of the current step {reference}'
        )
    return k


REANCHOR_STREAK = 5
"""Consecutive ``stamp_future`` rejections with one lead (within a period) that re-anchor a realtime
:class:`StepReference`: a stream, not a stray stamp, so the anchor came late."""


class StepReference:
    """The receiver's estimate of the current control step, for the ``stamp_future`` check.

    ``lockstep``: the newest step accepted so far (a graph in lockstep cannot run ahead of it by
    more than a step). ``realtime``: the newest accepted step extrapolated on the monotonic clock
    (``now_ns``, e.g. ``time.monotonic_ns()``) at one step per period. Until the first accepted
    message there is no reference (the first message anchors it). Pure: the caller passes the time.

    Realtime, a first message that arrived late (a receiver busy starting up) anchors the estimate that
    much behind, and every honest message after it then looks more than ``max_lead`` ahead, for good
    (seen in a CI-like run: a leader controller anchored 20 periods late dropped every state). So
    :meth:`check_future` re-anchors on :data:`REANCHOR_STREAK` rejections in a row, in non-decreasing step
    order, that agree on their lead within one period; a message that passes resets the count, so stray or
    forged future stamps among an honest stream never move it.
    """

    def __init__(self, period_ns: int, realtime: bool) -> None:
        self.period_ns = int(period_ns)
        self.realtime = realtime
        self._k: int | None = None
        self._at: int = 0
        self._streak = 0  # consecutive future rejections with one lead
        self._lead = 0
        self._streak_k = -1
        self.reanchors = 0

    def current(self, now_ns: int = 0) -> int | None:
        if self._k is None:
            return None
        if not self.realtime:
            return self._k
        return self._k + max(0, (int(now_ns) - self._at) // self.period_ns)

    def observe(self, k: int, now_ns: int = 0) -> None:
        """Record an accepted step (moves the anchor forward only)."""
        current = self.current(now_ns)
        if current is None or k > current:
            self._k, self._at = int(k), int(now_ns)

    def check_future(self, k: int, now_ns: int, max_lead: int, what: str = 'stamp') -> None:
        """``stamp_future`` if step ``k`` is more than ``max_lead`` ahead of :meth:`current` (none before
        the first accepted message), unless it completes a streak that re-anchors (see the class)."""
        current = self.current(now_ns)
        if current is None or k <= current + max_lead:
            self._streak = 0
            return
        lead = k - current
        if self.realtime and self._streak and abs(lead - self._lead) <= 1 and k >= self._streak_k:
            self._streak += 1
        else:
            self._streak, self._lead = 1, lead
        self._streak_k = k
        if self.realtime and self._streak >= REANCHOR_STREAK:
            self._k, self._at = int(k), int(now_ns)
            self._streak = 0
            self.reanchors += 1
            return
        step_of(k * self.period_ns, self.period_ns, what, reference=current, max_lead=max_lead)  # raises stamp_future


# --- frames and wrenches -----------------------------------------------------------------------

SENSOR_FRAME_ID = 'follower_ft_sensor'
"""``header.frame_id`` of the follower's F/T readings (``wrench``, ``ft_sensor_raw``) without ``sensor.frame_id``."""


def check_frame(frame_id: str, expected: str | Collection[str], what: str = 'wrench') -> str:
    """``frame_id`` must equal ``expected`` (or be one of them); reason ``frame``."""
    allowed = [expected] if isinstance(expected, str) else list(expected)
    if frame_id not in allowed:
        raise MessageError(
            'frame',
            f'{what}: frame {frame_id!r}, expected {allowed[0]!r}'
            + (f' (or one of {allowed})' if len(allowed) > 1 else ''),
        )
    return frame_id


def wrench(values: Any, frame_id: str, expected_frame: str | Collection[str], what: str = 'wrench') -> np.ndarray:
    """[fx, fy, fz, mx, my, mz] in the expected frame, all finite."""
    check_frame(frame_id, expected_frame, what)
    return vector(values, 6, what)


def target_force(
    values: Any, frame_id: str, expected_frames: Collection[str], what: str = 'target_wrench'
) -> np.ndarray | None:
    """An F_d override: the force part [fx, fy, fz], or None for "clear" (all three NaN).

    Anything else with a NaN/inf is ``non_finite``; the frame must be one of ``expected_frames``.
    """
    check_frame(frame_id, expected_frames, what)
    try:
        w = np.array(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise MessageError('non_finite', f'{what}: expected 6 numbers, got {_short(values)}') from None
    if w.shape != (6,):
        raise MessageError('length' if w.size else 'empty', f'{what}: expected 6 values, got shape {w.shape}')
    force = w[:3]
    if np.all(np.isnan(force)):
        return None
    if not np.all(np.isfinite(force)):
        raise MessageError(
            'non_finite', f'{what}: force must be all finite (set) or all NaN (clear), got {force.tolist()}'
        )
    return force
