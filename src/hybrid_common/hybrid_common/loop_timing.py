"""Per-cycle timing of a realtime loop, measured inside the node that runs it (no rclpy).

Every realtime node keeps a :class:`LoopTimingLog` and publishes the new rows about once a second
on ``<namespace>/loop_timing`` (std_msgs/Float64MultiArray, see :func:`layout_label`); the bag
analysis concatenates them. Measuring in the node itself, on ``time.monotonic_ns()``, keeps the
figures free of the recorder's own scheduling delays (the recorder is not part of the control loop
and runs at normal priority).

Rows, one per cycle, columns :data:`PLANT_FIELDS` for a plant, :data:`CONTROLLER_FIELDS` for a
node that answers messages (controllers, the F/T sensor):

``k``                  step index of the cycle
``wake_s``             start of the cycle on CLOCK_MONOTONIC [s] (system-wide: comparable across
                       processes, e.g. with a stall probe)
``period_s``           time since the previous cycle started (wake-up to wake-up); NaN for the first
``lateness_s``         plant: wake-up minus the ideal instant t_start + k T (the timer's lateness)
``command_latency_s``  plant: arrival of the command answering state k minus the publication of
                       state k, measured by the plant's clock; NaN if no command for step k arrived
                       before the next tick (a *late* command: the plant held the previous torque
                       for the whole period)
``compute_s``          controller/sensor: callback start to the publication of its output
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

RT_PRIORITY_ENV = 'HYBRID_RT_PRIORITY'
"""Environment variable: SCHED_FIFO priority of a node process (``hybrid_common.node_runner.tune_process``)."""

PLANT_FIELDS = ('k', 'wake_s', 'period_s', 'lateness_s', 'command_latency_s')
CONTROLLER_FIELDS = ('k', 'wake_s', 'period_s', 'compute_s')
PUBLISH_EVERY_S = 1.0
MISSED_FACTOR = 1.5
"""A period longer than this many nominal periods is a missed cycle."""


def layout_label(fields: tuple[str, ...]) -> str:
    """The label of a loop_timing message's second dimension: the column names joined by '|'."""
    return '|'.join(fields)


def fields_from_label(label: str) -> tuple[str, ...]:
    fields = tuple(label.split('|'))
    if fields not in (PLANT_FIELDS, CONTROLLER_FIELDS):
        raise ValueError(
            f'loop_timing: unknown column layout {label!r} (expected {layout_label(PLANT_FIELDS)!r} '
            f'or {layout_label(CONTROLLER_FIELDS)!r})'
        )
    return fields


class LoopTimingLog:
    """Rows of one node's loop; :meth:`drain` hands out the rows not yet published."""

    def __init__(self, fields: tuple[str, ...]) -> None:
        if fields not in (PLANT_FIELDS, CONTROLLER_FIELDS):
            raise ValueError(f'LoopTimingLog: unknown fields {fields}')
        self.fields = fields
        self._rows: list[tuple[float, ...]] = []
        self._last_start_ns: int | None = None

    def period_since_last(self, start_ns: int) -> float:
        """Seconds since the previous cycle's start (NaN for the first); remembers ``start_ns``."""
        last, self._last_start_ns = self._last_start_ns, start_ns
        return math.nan if last is None else (start_ns - last) * 1e-9

    def add(self, *row: float) -> None:
        if len(row) != len(self.fields):
            raise ValueError(f'LoopTimingLog.add: expected {len(self.fields)} values {self.fields}, got {len(row)}')
        self._rows.append(row)

    def drain(self) -> np.ndarray:
        """The rows added since the last drain, shape (n, len(fields))."""
        rows, self._rows = self._rows, []
        return np.array(rows, dtype=float).reshape(len(rows), len(self.fields))


@dataclass(frozen=True)
class LoopTimingSummary:
    """Figures of one node's loop (milliseconds)."""

    cycles: int
    missed_cycles: int  # periods > MISSED_FACTOR T
    jitter_p50_ms: float  # |period - T|
    jitter_p99_ms: float
    jitter_max_ms: float
    late_commands: int = 0  # plant: no command for the step before the next tick
    latency_p50_ms: float = math.nan  # plant: state -> command
    latency_p99_ms: float = math.nan
    latency_max_ms: float = math.nan
    lateness_p99_ms: float = math.nan  # plant: wake-up behind the ideal schedule
    compute_p50_ms: float = math.nan  # controller/sensor: callback to publication
    compute_p99_ms: float = math.nan


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) * 1e3 if values.size else math.nan


def summarize(rows: np.ndarray, fields: tuple[str, ...], period: float) -> LoopTimingSummary:
    """Jitter, latency and missed/late counts of one node's rows (see the module docstring)."""
    col = {f: i for i, f in enumerate(fields)}
    rows = rows[np.argsort(rows[:, col['k']], kind='stable')] if rows.size else rows.reshape(0, len(fields))
    periods = rows[:, col['period_s']]
    periods = periods[np.isfinite(periods)]
    jitter = np.abs(periods - period)
    out: dict[str, Any] = dict(
        cycles=int(rows.shape[0]),
        missed_cycles=int(np.sum(periods > MISSED_FACTOR * period)),
        jitter_p50_ms=_pct(jitter, 50),
        jitter_p99_ms=_pct(jitter, 99),
        jitter_max_ms=float(jitter.max()) * 1e3 if jitter.size else math.nan,
    )
    if fields == PLANT_FIELDS:
        latency = rows[1:, col['command_latency_s']]  # the first state is answered before the loop runs
        arrived = latency[np.isfinite(latency)]
        lateness = rows[:, col['lateness_s']]
        out.update(
            late_commands=int(latency.size - arrived.size),
            latency_p50_ms=_pct(arrived, 50),
            latency_p99_ms=_pct(arrived, 99),
            latency_max_ms=float(arrived.max()) * 1e3 if arrived.size else math.nan,
            lateness_p99_ms=_pct(lateness[np.isfinite(lateness)], 99),
        )
    else:
        compute = rows[:, col['compute_s']]
        out.update(compute_p50_ms=_pct(compute, 50), compute_p99_ms=_pct(compute, 99))
    return LoopTimingSummary(**out)
