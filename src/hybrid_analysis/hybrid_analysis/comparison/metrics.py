"""The comparison's figures of merit of one run: :func:`hybrid_analysis.analysis.compute_metrics` plus
the normal-force error, first-contact overshoot and settling, tangential synchronisation, leader lag,
contact loss and the stability verdict (definitions in the generated report's preamble).

The normal force is taken twice: as *measured* (the reading the law used, converted to the world frame:
noise, bias, tool weight, filter and delay included) and as *true* (the wall model's contact force at the
recorded plant state, :func:`true_contact_forces`). The targets of issue 14 are judged on the true force.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from arm_sim.contact import Wall
from arm_sim.model import ArmModel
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

CONTACT_LOSS_MAX = 0.01
"""*Converging* allows at most this share of the settled samples after first contact out of contact (no bouncing)."""

STABLE_MAX_TANGENTIAL_M = 0.05
"""A stable run keeps its tangential error against the leader below this after settling [m]."""

STABLE_MAX_FORCE_N = 500.0
"""A stable run keeps |F_n| below this after settling [N]."""

CONVERGED_WINDOW_S = 2.0
"""*Converging*: the true normal-force error stays within ±FORCE_BAND·F_d over the run's last 2 s [s]."""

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


def true_contact_forces(ts: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The contact force F_n the wall applies at each recorded plant state (q_k, q̇_k), along the wall normal:
    what the sensor would read without noise, bias, tool, filter or delay (builtin wall model)."""
    model = ArmModel(scenario.robot)
    data = model.new_data()
    wall = Wall(scenario.wall)
    n = int(np.argmax(np.abs(scenario.wall.normal)))
    nj = model.n_joints
    q0 = 1  # columns: t, q (nj), qd (nj), ...
    out = np.empty(len(ts))
    for k, row in enumerate(ts):
        q, qd = row[q0 : q0 + nj], row[q0 + nj : q0 + 2 * nj]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            out[k] = np.nan
            continue
        p, v = model.flange_point_state(data, q, qd)
        out[k] = wall.wrench(p, v)[n]
    return out


def _peak_ratio(t: np.ndarray, f_true: np.ndarray, f_dn: np.ndarray, scenario: Scenario) -> float | None:
    """Largest true F_n within IMPACT_WINDOW_S of first contact and of every later step of F_d, over the
    F_d reached at the end of that window (the targets' "first-contact and step peak / F_d")."""
    positive = f_dn > 0
    touch = positive & (f_true >= CONTACT_FRACTION_OF_FD * np.where(positive, f_dn, 1.0))
    if not touch.any():
        return None
    t0 = t[int(np.argmax(touch))]
    starts = [t0] + [s for s in scenario.follower.force_reference.step_times if s > t0]
    ratios = []
    for s in starts:
        window = (t >= s - SAMPLE_TIME_TOLERANCE_S) & (t <= s + IMPACT_WINDOW_S)
        if window.any() and f_dn[window][-1] > 0:
            ratios.append(float(np.max(f_true[window]) / f_dn[window][-1]))
    return max(ratios) if ratios else None


def _true_force_figures(
    t: np.ndarray, f_true: np.ndarray, f_dn: np.ndarray, late: np.ndarray, scenario: Scenario
) -> dict[str, Any]:
    """RMS of F_d - F_true (the same samples as the measured figure), the peak ratio and convergence."""
    keep = late & outside_step_transients(t, scenario.follower.force_reference.step_times)
    err = (f_dn - f_true)[keep]
    end = t >= t[-1] - CONVERGED_WINDOW_S
    tail = np.abs(f_dn - f_true)[end]
    bound = FORCE_BAND * np.abs(f_dn[end])
    return {
        'true_normal_force_rms_error_N': _rms(err) if np.all(np.isfinite(err)) else None,
        'peak_force_ratio': _peak_ratio(t, f_true, f_dn, scenario),
        'converged': bool(np.all(np.isfinite(tail)) and np.all(tail <= bound)),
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
    n, _ = _axes(scenario)
    y = ts[late, COL['x'] + n]
    return {
        'normal_position_range_m': float(np.ptp(y)) if y.size else None,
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
    # bouncing is judged once the tool has touched: a law that approaches slowly (hybrid_robust's guarded
    # approach) and first touches after t = 5 s is not out of contact before it arrives
    touched = out['first_contact_time_s']
    judged = late & (f_dn > 0) & (t >= (touched if touched is not None else np.inf))
    out['contact_loss_fraction'] = float(np.mean(f_n[judged] < CONTACT_LOSS_FORCE_N)) if judged.any() else None
    out.update(_verdict(ts, f_n, late, out['tangential_sync_max_m']))
    out.update(_true_force_figures(t, true_contact_forces(ts, scenario), f_dn, late, scenario))
    loss = out['contact_loss_fraction']
    out['converging'] = bool(out['stable'] and out['converged'] and (loss is None or loss <= CONTACT_LOSS_MAX))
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
