"""Parameters of the follower's safety layer (watchdogs, guards, limits, joint hold) and their validation.

No rclpy: the follower node declares them as ROS parameters with these names and checks every value
with :func:`check_safety_parameter`; :class:`hybrid_follower.safety.SafeController` reads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from arm_sim.euler import EULER_GUARD_COS
from arm_sim.hold import DEFAULT_DAMPING, DEFAULT_STIFFNESS

MIN_SINGULAR_VALUE = 1e-3
"""σ_s of the kinematic-singularity guard: below σ_min(J) = σ_s the damped inverse gets γ >= σ_s²,
which bounds its gain by 1/(2 σ_s) = 500. σ_s² equals the default γ
(:data:`arm_sim.task_space.JACOBIAN_DAMPING`), so with both defaults the guard only flags."""


@dataclass(frozen=True)
class SafetyParams:
    """Watchdog and guard parameters of the follower node (names = its ROS parameters)."""

    leader_stale_periods: int = 3  # leader data older than this many control periods -> hold
    wrench_stale_periods: int = 3  # wrench older -> force axes fall back
    state_stale_periods: int = 3  # own state older (realtime watchdog) -> reported, no command
    max_lead_periods: int = 10  # a stamp further ahead of the current step is 'stamp_future'
    min_singular_value: float = MIN_SINGULAR_VALUE  # σ_s of the kinematic-singularity guard
    euler_guard_cos: float = EULER_GUARD_COS  # |cos θ| below this -> Euler guard (hold threshold)
    max_contact_force: float = 100.0  # N; |F| above -> back off
    force_release_ratio: float = 0.8  # back-off ends when |F| < ratio * max_contact_force
    hold_stiffness: float = DEFAULT_STIFFNESS  # 1/s², joint hold
    hold_damping: float = DEFAULT_DAMPING  # 1/s, joint hold
    resync_after_periods: int = 10  # a gap longer than this (own steps, or leader held) -> resynchronize
    resync_time_s: float = 0.5  # s; the blend from the last synchronized leader pose to the leader's (0: none)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


_INT_PARAMS = {
    'leader_stale_periods',
    'wrench_stale_periods',
    'state_stale_periods',
    'max_lead_periods',
    'resync_after_periods',
}
_NONNEG_PARAMS = {'min_singular_value', 'hold_stiffness', 'resync_time_s'}
PARAMETER_DOCS = {
    'leader_stale_periods': 'an integer >= 1 (control periods)',
    'wrench_stale_periods': 'an integer >= 1 (control periods)',
    'state_stale_periods': 'an integer >= 1 (control periods)',
    'max_lead_periods': 'an integer >= 1 (control periods)',
    'min_singular_value': 'a finite number >= 0 (0 disables the kinematic guard)',
    'euler_guard_cos': 'a number in [0, 1) (0 = only the core singularity check)',
    'max_contact_force': 'a finite positive number [N]',
    'force_release_ratio': 'a number in (0, 1)',
    'hold_stiffness': 'a finite number >= 0 [1/s^2]',
    'hold_damping': 'a finite positive number [1/s]',
    'resync_after_periods': 'an integer >= 1 (control periods)',
    'resync_time_s': 'a finite number >= 0 [s] (0 disables the resynchronization blend)',
}
"""What each safety parameter accepts (the text of the validation error)."""
PARAMETER_RANGES: dict[str, tuple[float, float | None]] = {
    'leader_stale_periods': (1, None),
    'wrench_stale_periods': (1, None),
    'state_stale_periods': (1, None),
    'max_lead_periods': (1, None),
    'min_singular_value': (0.0, None),
    'euler_guard_cos': (0.0, 1.0),
    'max_contact_force': (0.0, None),
    'force_release_ratio': (0.0, 1.0),
    'hold_stiffness': (0.0, None),
    'hold_damping': (0.0, None),
    'resync_after_periods': (1, None),
    'resync_time_s': (0.0, None),
}
"""The closed interval (low, high; None = unbounded) that contains every valid value of each safety
parameter: the ROS descriptor's range. Where :data:`PARAMETER_DOCS` excludes an end (``> 0``, ``< 1``)
or infinity, :func:`check_safety_parameter` rejects it (a ROS range always includes both ends)."""


def check_safety_parameter(name: str, value: Any) -> str | None:
    """None if ``value`` is valid for safety parameter ``name``, else the reason (naming it)."""
    expected = PARAMETER_DOCS[name]
    bad = f"parameter '{name}': expected {expected}, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return bad
    if name in _INT_PARAMS:
        return None if isinstance(value, int) and value >= 1 else bad
    if not math.isfinite(value):
        return bad
    if name == 'force_release_ratio':
        return None if 0 < value < 1 else bad
    if name == 'euler_guard_cos':
        return None if 0 <= value < 1 else bad
    if name in _NONNEG_PARAMS:
        return None if value >= 0 else bad
    return None if value > 0 else bad


def safety_params_from(values: dict[str, Any]) -> SafetyParams:
    """Validated :class:`SafetyParams` (unknown names raise KeyError; bad values ValueError)."""
    for name, value in values.items():
        reason = check_safety_parameter(name, value)
        if reason:
            raise ValueError(reason)
    changes: dict[str, Any] = {k: (int(v) if k in _INT_PARAMS else float(v)) for k, v in values.items()}
    return replace(SafetyParams(), **changes)
