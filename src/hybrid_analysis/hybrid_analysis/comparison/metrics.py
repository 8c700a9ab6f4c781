"""The comparison's figures of merit of one run: :func:`hybrid_analysis.analysis.compute_metrics` plus
the normal-force error, first-contact overshoot and settling, tangential synchronisation, leader lag,
contact loss and the stability verdict (definitions in the generated report's preamble).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hybrid_bringup.scenario import Scenario

from hybrid_analysis.analysis import (
    COL,
    IMPACT_WINDOW_S,
    SAMPLE_TIME_TOLERANCE_S,
    SETTLING_TIME_S,
    after_settling,
    compute_metrics,
    outside_step_transients,
    task_errors,
)

FORCE_BAND = 0.05
"""Settled force: F_n within ±5 % of F_d (``force_settling_time_s``)."""

CONTACT_FRACTION_OF_FD = 0.1
"""First contact for the overshoot and the settling time: F_n ≥ 10 % of F_d."""

CONTACT_LOSS_FORCE_N = 0.1
"""Out of contact for ``contact_loss_fraction``: F_n below this while F_d > 0 [N]."""

STABLE_MAX_TANGENTIAL_M = 0.05
"""A stable run keeps its tangential error against the leader below this after settling [m]."""

STABLE_MAX_FORCE_N = 500.0
"""A stable run keeps |F_n| below this after settling [N]."""

BASE_KEYS = (
    'first_contact_time_s',
    'peak_impact_force_N',
    'peak_force_N',
    'contact_fraction_after_first_contact',
    'rms_position_error_m',
    'force_error_rms_N',
)
"""The figures of :func:`~hybrid_analysis.analysis.compute_metrics` the comparison keeps."""


def _rms(x: np.ndarray) -> float | None:
    x = np.atleast_2d(np.asarray(x, dtype=float).T).T
    return None if x.size == 0 else float(np.sqrt(np.mean(np.sum(x * x, axis=1))))


def _axes(scenario: Scenario) -> tuple[int, list[int]]:
    """(index of the wall normal, indices of the two tangential axes)."""
    n = int(np.argmax(np.abs(scenario.wall.normal)))
    return n, [i for i in range(3) if i != n]


def _normal_force_errors(
    t: np.ndarray, f_n: np.ndarray, f_dn: np.ndarray, late: np.ndarray, scenario: Scenario
) -> dict[str, float | None]:
    """RMS and max of F_d - F_n, settled and outside the step transients."""
    keep = late & outside_step_transients(t, scenario.follower.force_reference.step_times)
    f_err = (f_dn - f_n)[keep]
    return {
        'normal_force_rms_error_N': _rms(f_err),
        'normal_force_max_error_N': float(np.max(np.abs(f_err))) if f_err.size else None,
    }


def _synchronisation(ts: np.ndarray, scenario: Scenario, late: np.ndarray) -> dict[str, float | None]:
    """Tangential and orientation errors against the leader's measured pose; the leader's own lag."""
    t = ts[:, COL['t']]
    _, tangential = _axes(scenario)
    err = task_errors(ts)
    tan = err[:, tangential]
    tan_norm = np.linalg.norm(tan, axis=1)
    # leader lag: the leader's measured pose against its own desired trajectory (tangential axes)
    xd = np.array([scenario.leader.trajectory.sample(float(tk))[0][:3] for tk in t])
    return {
        'tangential_sync_rms_m': _rms(tan[late]),
        'tangential_sync_max_m': float(tan_norm[late].max()) if late.any() else None,
        'orientation_rms_rad': _rms(err[late][:, 3:]),
        'leader_lag_rms_m': _rms((xd - ts[:, COL['xl'] : COL['xl'] + 3])[late][:, tangential]),
    }


def _first_contact_response(
    t: np.ndarray, f_n: np.ndarray, f_dn: np.ndarray, scenario: Scenario
) -> dict[str, float | None]:
    """First contact (F_n ≥ 10 % of F_d), the overshoot within the impact window and the settling time."""
    overshoot = settling = contact_time = None
    positive = f_dn > 0
    touch = positive & (f_n >= CONTACT_FRACTION_OF_FD * np.where(positive, f_dn, 1.0))
    if touch.any():
        k0 = int(np.argmax(touch))
        t0 = t[k0]
        window = (t >= t0) & (t <= t0 + IMPACT_WINDOW_S)
        f_ref = f_dn[window].max()
        overshoot = float(max(0.0, f_n[window].max() - f_ref) / f_ref * 100.0)
        later_steps = [s for s in scenario.follower.force_reference.step_times if s > t0 + SAMPLE_TIME_TOLERANCE_S]
        end = min(later_steps) if later_steps else t[-1] + scenario.control_period
        segment = (t >= t0) & (t < end - SAMPLE_TIME_TOLERANCE_S)
        inside = np.abs(f_n - f_dn) <= FORCE_BAND * np.abs(f_dn)
        seg_idx = np.flatnonzero(segment)
        outside = seg_idx[~inside[seg_idx]]
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] < seg_idx[-1]:
            settling = float(t[outside[-1] + 1] - t0)
        contact_time = float(t0)
    return {
        'force_contact_time_s': contact_time,
        'first_contact_overshoot_pct': overshoot,
        'force_settling_time_s': settling,
    }  # settling None: never settled before the next step / the end


def _verdict(ts: np.ndarray, f_n: np.ndarray, late: np.ndarray, tangential_max: float | None) -> dict[str, Any]:
    """Finite, and bounded after settling (tangential error, |F_n|): stable; else the reason."""
    finite = bool(np.all(np.isfinite(ts)))
    peak_late = float(np.max(np.abs(f_n[late]))) if late.any() else 0.0
    stable = bool(finite and (tangential_max or 0.0) < STABLE_MAX_TANGENTIAL_M and peak_late < STABLE_MAX_FORCE_N)
    reason = (
        None
        if stable
        else (
            'non-finite'
            if not finite
            else f'bounds exceeded after {SETTLING_TIME_S:g} s (tangential max '
            f'{tangential_max:.3g} m, |F_n| max {peak_late:.3g} N)'
        )
    )
    return {'finite': finite, 'stable': stable, 'unstable_reason': reason}


def comparison_metrics(ts: np.ndarray, scenario: Scenario) -> dict[str, Any]:
    """analysis.compute_metrics plus the comparison's figures of merit (module docstring of the report)."""
    base = compute_metrics(ts, scenario, mode='headless', wall_time_s=0.0)
    t = ts[:, COL['t']]
    n, _ = _axes(scenario)
    f_n, f_dn = ts[:, COL['fx'] + n], ts[:, COL['fdx'] + n]
    late = after_settling(t)
    out: dict[str, Any] = {k: base[k] for k in BASE_KEYS}
    out.update(_normal_force_errors(t, f_n, f_dn, late, scenario))
    out.update(_synchronisation(ts, scenario, late))
    out.update(_first_contact_response(t, f_n, f_dn, scenario))
    positive = f_dn > 0
    out['contact_loss_fraction'] = (
        float(np.mean(f_n[late & positive] < CONTACT_LOSS_FORCE_N)) if (late & positive).any() else None
    )
    out.update(_verdict(ts, f_n, late, out['tangential_sync_max_m']))
    return out


def series(ts: np.ndarray, scenario: Scenario, every: int = 2) -> dict[str, list[float | None]]:
    """Every ``every``-th sample of t, F_n, F_d and the tangential error (6 significant digits) for the plots."""
    n, tangential = _axes(scenario)
    err = task_errors(ts)[:, :3]
    sl = slice(None, None, every)

    def r(a: np.ndarray) -> list[float | None]:
        return [float(f'{v:.6g}') if math.isfinite(v) else None for v in a[sl]]

    return {
        't': r(ts[:, COL['t']]),
        'f_n': r(ts[:, COL['fx'] + n]),
        'f_d': r(ts[:, COL['fdx'] + n]),
        'e_tan': r(np.linalg.norm(err[:, tangential], axis=1)),
    }
