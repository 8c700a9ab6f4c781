"""Figures of merit (DESIGN section 10), ``timeseries.csv`` and thesis-style plots of one run.

Everything is computed from the time-series columns alone (joint states, poses, wrenches), so a
headless run and a recorded bag analysed later give the same numbers from the same code.

Metric definitions (t >= 5 s unless stated):
* ``rms_position_error_m``: RMS over time of the norm of X_l - X on the position-controlled
  translational axes (S_p); ``max_position_error_after_5s_m`` its maximum.
* ``rms_orientation_error_rad``: same for the position-controlled Euler angles (errors wrapped).
* ``force_error_rms_N``: RMS of F_d - F on the force-controlled axes, excluding the 1 s after
  each step in F_d; null when no axis is force-controlled.
* ``peak_force_N``: largest |F| (force part) over the whole run.
* ``first_contact_time_s``: first sample with |F| > ``CONTACT_THRESHOLD_N`` (null if never);
  ``peak_impact_force_N``: largest |F| within ``IMPACT_WINDOW_S`` after it;
  ``contact_fraction_after_first_contact``: share of samples in contact from then on.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.euler import wrap_angle
from arm_sim.model import ArmModel
from arm_sim.task_space import task_state
from hybrid_bringup.headless import TIMESERIES_COLUMNS, timeseries_columns
from hybrid_bringup.scenario import Scenario

CONTACT_THRESHOLD_N = 1e-3
"""A sample is in contact when the measured |F| (force part) exceeds this [N]."""

IMPACT_WINDOW_S = 1.0
"""The impact after first contact: ``peak_impact_force_N`` is the largest |F| within this long after it [s]."""

SETTLING_TIME_S = 5.0
"""Start of the settled part of a run: the error and force figures of merit are taken over t ≥ 5 s
(DESIGN section 10), here, in the comparison metrics and in the report's checks."""

STEP_EXCLUSION_S = 1.0
"""The transient after a step in F_d: this long after each step is left out of the force-error figures
(DESIGN section 10); the report looks for the step's spike inside it [s]."""

SAMPLE_TIME_TOLERANCE_S = 1e-9
"""Slack when a sample time (k T in floating point) is compared with the edge of a time window [s]."""

COL = {name: i for i, name in enumerate(TIMESERIES_COLUMNS)}
"""Column index of each ``timeseries.csv`` column (DESIGN section 10) of a thesis-arm run (6 joints)."""


def scenario_columns(scenario: Scenario) -> tuple[str, ...]:
    """The ``timeseries.csv`` columns of a scenario's runs: the joint columns follow each arm's joint count."""
    return timeseries_columns(scenario.robot.n_joints, scenario.leader_robot.n_joints)


def column_index(scenario: Scenario) -> dict[str, int]:
    """Column index of each time-series column of a scenario's runs (:data:`COL` for the thesis arm)."""
    return {name: i for i, name in enumerate(scenario_columns(scenario))}


def _block(ts: np.ndarray, first: str, n: int = 6, cols: dict[str, int] = COL) -> np.ndarray:
    i = cols[first]
    return ts[:, i : i + n]


def task_errors(ts: np.ndarray, cols: dict[str, int] = COL) -> np.ndarray:
    """X_l - X per row, Euler components wrapped."""
    err = _block(ts, 'xl', cols=cols) - _block(ts, 'x', cols=cols)
    err[:, 3:] = wrap_angle(err[:, 3:])
    return err


def task_velocities(model: ArmModel, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Ẋ = J_a q̇ per row (for the velocity-error plots)."""
    data = model.new_data()
    out = np.empty((len(qd), 6))
    prev = None
    for k in range(len(q)):
        st = task_state(model.terms(data, q[k], qd[k]), qd[k], prev)
        prev = st.pose[3:]
        out[k] = st.velocity
    return out


def _rms(x: np.ndarray) -> float | None:
    return None if x.size == 0 else float(np.sqrt(np.mean(np.sum(x * x, axis=1))))


def after_settling(t: np.ndarray) -> np.ndarray:
    """Mask of the samples at t ≥ :data:`SETTLING_TIME_S`."""
    return t >= SETTLING_TIME_S - SAMPLE_TIME_TOLERANCE_S


def step_transient(t: np.ndarray, t_step: float) -> np.ndarray:
    """Mask of the samples in [t_step, t_step + :data:`STEP_EXCLUSION_S`): the transient of a step in F_d."""
    return (t >= t_step - SAMPLE_TIME_TOLERANCE_S) & (t < t_step + STEP_EXCLUSION_S - SAMPLE_TIME_TOLERANCE_S)


def outside_step_transients(t: np.ndarray, step_times: tuple[float, ...] | list[float]) -> np.ndarray:
    """Mask of the samples outside every step transient (:func:`step_transient`) of ``step_times``."""
    keep = np.ones(len(t), dtype=bool)
    for t_step in step_times:
        keep &= ~step_transient(t, t_step)
    return keep


def _tracking_errors(ts: np.ndarray, scenario: Scenario, late: np.ndarray) -> dict[str, Any]:
    """RMS and max of X_l - X on the position-controlled axes (S_p) over the settled samples."""
    s_p = scenario.follower.control.selection_position.astype(bool)
    err = task_errors(ts, column_index(scenario))
    pos_err = err[late][:, np.flatnonzero(s_p[:3])]
    rot_err = err[late][:, 3 + np.flatnonzero(s_p[3:])]
    return {
        'rms_position_error_m': _rms(pos_err),
        'rms_orientation_error_rad': _rms(rot_err),
        'max_position_error_after_5s_m': float(np.linalg.norm(pos_err, axis=1).max()) if pos_err.size else None,
    }


def _force_error_rms(ts: np.ndarray, scenario: Scenario, late: np.ndarray) -> float | None:
    """RMS of F_d - F on the force-controlled axes (S_f), settled and outside the step transients."""
    s_f = scenario.follower.control.effective_selection_force.astype(bool)
    if not s_f.any():
        return None
    cols = column_index(scenario)
    keep = late & outside_step_transients(ts[:, cols['t']], scenario.follower.force_reference.step_times)
    return _rms((_block(ts, 'fdx', cols=cols) - _block(ts, 'fx', cols=cols))[keep][:, np.flatnonzero(s_f)])


def _contact_figures(t: np.ndarray, force_mag: np.ndarray) -> dict[str, float | None]:
    """First contact (|F| > :data:`CONTACT_THRESHOLD_N`), the impact peak after it and the share in contact."""
    in_contact = force_mag > CONTACT_THRESHOLD_N
    if not in_contact.any():
        return {'first_contact_time_s': None, 'peak_impact_force_N': None, 'contact_fraction_after_first_contact': None}
    k0 = int(np.argmax(in_contact))
    window = (t >= t[k0]) & (t <= t[k0] + IMPACT_WINDOW_S)
    return {
        'first_contact_time_s': float(t[k0]),
        'peak_impact_force_N': float(force_mag[window].max()),
        'contact_fraction_after_first_contact': float(in_contact[k0:].mean()),
    }


def compute_metrics(
    ts: np.ndarray,
    scenario: Scenario,
    *,
    mode: str,
    wall_time_s: float,
    dropped_messages: int = 0,
    saturated_steps: int = 0,
) -> dict[str, Any]:
    """The figures of merit of one run (module docstring; DESIGN section 10) from its time series."""
    cols = column_index(scenario)
    t = ts[:, cols['t']]
    late = after_settling(t)
    force_desired = _block(ts, 'fdx', cols=cols)
    force_mag = np.linalg.norm(_block(ts, 'fx', cols=cols)[:, :3], axis=1)
    duration = round(float(t[-1] + scenario.control_period), 9) if len(t) else 0.0
    contact = _contact_figures(t, force_mag)
    return {
        'scenario': scenario.name,
        'mode': mode,
        'controller': scenario.follower.control.controller,
        'duration_s': duration,
        'wall_time_s': float(wall_time_s),
        'real_time_factor': float(duration / wall_time_s) if wall_time_s > 0 else None,
        **_tracking_errors(ts, scenario, late),
        'force_error_rms_N': _force_error_rms(ts, scenario, late),
        'peak_force_N': float(force_mag.max()) if len(force_mag) else 0.0,
        **contact,
        'final_force_N': float(force_mag[-1]) if len(force_mag) else 0.0,
        'final_desired_force_N': float(np.linalg.norm(force_desired[-1, :3])) if len(force_desired) else 0.0,
        'dropped_messages': int(dropped_messages),
        'saturated_steps': int(saturated_steps),
        'finite': bool(np.all(np.isfinite(ts))),
    }


def write_timeseries_csv(ts: np.ndarray, path: Path, columns: tuple[str, ...] = TIMESERIES_COLUMNS) -> None:
    if ts.ndim == 2 and ts.shape[1] != len(columns):
        raise ValueError(f'{path}: {ts.shape[1]} columns in the time series, {len(columns)} column names')
    with open(path, 'w', newline='') as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in ts:
            writer.writerow([repr(float(v)) for v in row])


def read_timeseries_csv(path: Path, columns: tuple[str, ...] | None = None) -> np.ndarray:
    """The array of a ``timeseries.csv``; its header must be this project's layout (for ``columns``, or for
    any joint count when None)."""
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        header = tuple(next(reader))
        expected = columns if columns is not None else _layout_of(header)
        if header != expected:
            raise ValueError(f'{path}: unexpected header (not a timeseries.csv of this project)')
        return np.array([[float(v) for v in row] for row in reader])


def _layout_of(header: tuple[str, ...]) -> tuple[str, ...] | None:
    """The project's layout with the joint counts this header has (None if it has none)."""
    n = sum(1 for name in header if name.startswith('qd') and name[2:].isdigit())
    nl = sum(1 for name in header if name.startswith('qdl') and name[3:].isdigit())
    return timeseries_columns(n, nl) if n and nl else None


def write_metrics(metrics: dict[str, Any], path: Path) -> None:
    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v

    path.write_text(json.dumps({k: clean(v) for k, v in metrics.items()}, indent=2) + '\n')


_AXIS_LABELS = ('x', 'y', 'z', 'φ', 'θ', 'ψ')


def _plot_errors_force(ts: np.ndarray, scenario: Scenario, model: ArmModel, path: Path) -> None:
    """Position, orientation and velocity errors and the normal force over time (thesis Figs. 5.3-5.13)."""
    import matplotlib.pyplot as plt

    cols = column_index(scenario)
    n, nl = scenario.robot.n_joints, scenario.leader_robot.n_joints
    t = ts[:, cols['t']]
    control = scenario.follower.control
    s_p = control.selection_position.astype(bool)
    s_f = control.effective_selection_force.astype(bool)
    err = task_errors(ts, cols)
    follower_vel = task_velocities(model, _block(ts, 'q1', n, cols), _block(ts, 'qd1', n, cols))
    leader_model = model if scenario.leader_robot is scenario.robot else ArmModel(scenario.leader_robot)
    vel_err = task_velocities(leader_model, _block(ts, 'ql1', nl, cols), _block(ts, 'qdl1', nl, cols)) - follower_vel
    force, force_desired = _block(ts, 'fx', cols=cols), _block(ts, 'fdx', cols=cols)
    normal_axis = int(np.argmax(np.abs(scenario.wall.normal)))

    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    for i in np.flatnonzero(s_p[:3]):
        axes[0].plot(t, err[:, i], label=f'{_AXIS_LABELS[i]} [m]')
    axes[0].set_ylabel('position error\n$X_l - X$ (S_p)')
    for i in 3 + np.flatnonzero(s_p[3:]):
        axes[1].plot(t, err[:, i], label=f'{_AXIS_LABELS[i]} [rad]')
    axes[1].set_ylabel('orientation error [rad]')
    for i in np.flatnonzero(s_p):
        axes[2].plot(t, vel_err[:, i], label=_AXIS_LABELS[i])
    for i in np.flatnonzero(s_f):
        axes[2].plot(t, follower_vel[:, i], '--', label=f'{_AXIS_LABELS[i]}: velocity $\\dot X$ (S_f axis)')
    axes[2].set_ylabel('velocity error\n$\\dot X_l - \\dot X$')
    axes[3].plot(t, force[:, normal_axis], label='F (measured)')
    axes[3].plot(t, force_desired[:, normal_axis], 'k--', label='$F_d$')
    axes[3].set_ylabel(f'force along {_AXIS_LABELS[normal_axis]} [N]')
    axes[3].set_xlabel('t [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(loc='upper right', fontsize=8)
    fig.suptitle(f'{scenario.name} (thesis Fig. {scenario.thesis_figure}): {control.controller}')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_path(ts: np.ndarray, scenario: Scenario, path: Path) -> None:
    """The follower's and the leader's XYZ paths with the wall plane."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection='3d')
    cols = column_index(scenario)
    pose, leader = _block(ts, 'x', cols=cols), _block(ts, 'xl', cols=cols)
    ax.plot(pose[:, 0], pose[:, 1], pose[:, 2], label='follower')
    ax.plot(leader[:, 0], leader[:, 1], leader[:, 2], '--', label='leader')
    # The wall plane n·x = offset over the path's extent (the thesis's wall y = 0.8, a table z = h, ...).
    normal, offset = np.asarray(scenario.wall.normal), scenario.wall.offset
    axis = int(np.argmax(np.abs(normal)))
    others = [i for i in range(3) if i != axis]
    lo, hi = pose[:, :3].min(axis=0) - 0.1, pose[:, :3].max(axis=0) + 0.1
    grid = np.meshgrid(np.linspace(lo[others[0]], hi[others[0]], 2), np.linspace(lo[others[1]], hi[others[1]], 2))
    plane = [np.zeros_like(grid[0])] * 3
    plane[others[0]], plane[others[1]] = grid
    plane[axis] = (offset - normal[others[0]] * grid[0] - normal[others[1]] * grid[1]) / normal[axis]
    ax.plot_surface(*plane, alpha=0.2, color='gray')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.set_title(f'{scenario.name}: XYZ path, wall {_AXIS_LABELS[axis]} = {offset} m')
    ax.legend()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_run(ts: np.ndarray, scenario: Scenario, model: ArmModel, out_dir: Path) -> list[Path]:
    """Figures in the layout of the thesis's 5.3-5.13: errors, velocity errors, force; XYZ path."""
    import matplotlib

    matplotlib.use('Agg')

    out_dir.mkdir(parents=True, exist_ok=True)
    errors_png, path_png = out_dir / 'errors_force.png', out_dir / 'path_xyz.png'
    _plot_errors_force(ts, scenario, model, errors_png)
    _plot_path(ts, scenario, path_png)
    return [errors_png, path_png]


def write_run_outputs(
    ts: np.ndarray, scenario: Scenario, out_dir: Path, metrics: dict[str, Any], plots: bool = True
) -> list[Path]:
    """``metrics.json``, ``timeseries.csv``, ``scenario.yaml`` and ``plots/`` into ``out_dir``."""
    import yaml

    out_dir.mkdir(parents=True, exist_ok=True)
    write_metrics(metrics, out_dir / 'metrics.json')
    write_timeseries_csv(ts, out_dir / 'timeseries.csv', scenario_columns(scenario))
    (out_dir / 'scenario.yaml').write_text(yaml.safe_dump(scenario.source, sort_keys=False))
    files = [out_dir / 'metrics.json', out_dir / 'timeseries.csv', out_dir / 'scenario.yaml']
    if plots:
        files += plot_run(ts, scenario, ArmModel(scenario.robot), out_dir / 'plots')
    return files
