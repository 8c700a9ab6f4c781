"""Exact stamps on the control grid.

Stamps are integer nanoseconds on the control grid, ``t_k = k * period_ns`` with
``period_ns = round(period * 1e9)``, so a stamp names its step exactly (:func:`step_index`) and two
nodes never disagree by a rounding error. Numerical code uses ``k * period`` (a float), exactly as
the headless loop does, never the stamp converted back to seconds.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time

from hybrid_common import validation


def period_ns(period: float) -> int:
    """The control period in integer nanoseconds (``round(period * 1e9)``, must be >= 1)."""
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise ValueError(f'period: expected a positive number of seconds, got {period!r}')
    ns = round(period * 1e9)
    if ns < 1:
        raise ValueError(f'period: {period} s is shorter than 1 ns')
    return ns


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_to_ns(stamp: Time) -> int:
    """A message stamp as integer nanoseconds (:class:`MessageError` ``stamp_off_grid`` if malformed)."""
    return validation.stamp_ns(stamp.sec, stamp.nanosec)


def step_stamp(k: int, period: float) -> Time:
    """The stamp of control step ``k``: exactly ``k * period_ns`` nanoseconds."""
    return stamp_from_ns(k * period_ns(period))


def step_index(stamp: Time, period: float) -> int:
    """The control step a stamp names. Raises :class:`MessageError` if it is not on the grid."""
    return validation.step_of(stamp_to_ns(stamp), period_ns(period))


def step_time(k: int, period: float) -> float:
    """t_k as the numerical code uses it: ``k * period``, the same float the headless loop uses."""
    return k * period
