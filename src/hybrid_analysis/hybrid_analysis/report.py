"""The chapter-5 report: every scenario's figures, its figures of merit, and the thesis's observation
each run is checked against, with a pass/fail mark computed from the metrics (never by hand).

    python scripts/run_all.py --all            # runs the ten scenarios (lockstep) and writes report/
    python -m hybrid_analysis.report RUNS_DIR  # (re)writes report/ from an existing --all folder
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.model import ArmModel
from hybrid_bringup.scenario import Scenario, load_scenario

from hybrid_analysis.analysis import (
    COL,
    CONTACT_THRESHOLD_N,
    SETTLING_TIME_S,
    STEP_EXCLUSION_S,
    after_settling,
    read_timeseries_csv,
    step_transient,
)

REPORT_DIR = Path('report')
"""Default output folder of the report command (relative to the working directory; the repository keeps
its report in ``report/``)."""

SPIKE_FACTOR = 1.2
"""A force spike (at first impact, at a step of F_d) is a peak above 120 % of the F_d it overshoots."""

Metrics = dict[str, Any]


@dataclass(frozen=True)
class Observation:
    """One qualitative statement of the thesis and the computed check that decides it."""

    text: str
    check: Callable[[Metrics, np.ndarray, Scenario], tuple[bool, str]]


def _converges(m: Metrics, ts: np.ndarray, sc: Scenario) -> tuple[bool, str]:
    pos, rot = m['rms_position_error_m'], m['rms_orientation_error_rad']
    ok = pos is not None and rot is not None and pos < 1e-3 and rot < 1e-2
    return ok, f'RMS S_p error after {SETTLING_TIME_S:g} s: {pos:.2e} m, {rot:.2e} rad (< 1 mm, < 0.01 rad)'


def _force_tracks(limit: float) -> Callable[[Metrics, np.ndarray, Scenario], tuple[bool, str]]:
    def check(m: Metrics, ts: np.ndarray, sc: Scenario) -> tuple[bool, str]:
        f = m['force_error_rms_N']
        return f is not None and f < limit, f'force RMS error after {SETTLING_TIME_S:g} s: {f:.3g} N (< {limit} N)'

    return check


def _impact_spike(m: Metrics, ts: np.ndarray, sc: Scenario) -> tuple[bool, str]:
    t0 = m['first_contact_time_s']
    if t0 is None:
        return False, 'never in contact'
    f_d = sc.follower.force_reference.magnitude(t0)
    peak = m['peak_impact_force_N']
    return peak > SPIKE_FACTOR * f_d, (
        f'first contact at {t0:.2f} s, peak {peak:.1f} N vs F_d {f_d:.1f} N (> {SPIKE_FACTOR * 100:g} %)'
    )


def _step_spike(m: Metrics, ts: np.ndarray, sc: Scenario) -> tuple[bool, str]:
    steps = sc.follower.force_reference.step_times
    if not steps:
        return False, 'no step in F_d'
    t_step, t = steps[0], ts[:, COL['t']]
    window = step_transient(t, t_step)
    if not window.any():
        return False, f'run shorter than {t_step + STEP_EXCLUSION_S:g} s'
    peak = float(ts[window, COL['fy']].max())
    f_new = sc.follower.force_reference.magnitude(t_step)
    return peak > SPIKE_FACTOR * f_new, (
        f'peak force in [{t_step:g}, {t_step + STEP_EXCLUSION_S:g}) s: {peak:.1f} N '
        f'vs new F_d {f_new:g} N (> {SPIKE_FACTOR * 100:g} %)'
    )


def _never_contacts(m: Metrics, ts: np.ndarray, sc: Scenario) -> tuple[bool, str]:
    t0 = m['first_contact_time_s']
    return t0 is None, 'no contact in the whole run' if t0 is None else f'contact at {t0:.2f} s'


def _settled_mean_normal_force(ts: np.ndarray) -> float:
    late = after_settling(ts[:, COL['t']])
    return float(ts[late, COL['fy']].mean()) if late.any() else 0.0


def _presses_harder(m: Metrics, ts: np.ndarray, sc: Scenario) -> tuple[bool, str]:
    mean = _settled_mean_normal_force(ts)
    return mean > 5.0, (
        f'mean normal force after {SETTLING_TIME_S:g} s: {mean:.1f} N (> 5 N; position_exact presses ~0 N)'
    )


def _exact_force_small(m: Metrics, ts: np.ndarray, sc: Scenario) -> tuple[bool, str]:
    mean = _settled_mean_normal_force(ts)
    return mean < 1.0, (
        f'mean normal force after {SETTLING_TIME_S:g} s: {mean:.2f} N ("within an acceptable range", < 1 N)'
    )


CONVERGES = Observation('position/velocity errors on the S_p axes converge to zero', _converges)
OBSERVATIONS: dict[str, list[Observation]] = {
    'const_step': [
        CONVERGES,
        Observation('force converges to F_d (constant position)', _force_tracks(0.5)),
        Observation('force spike at first impact', _impact_spike),
        Observation('spike at the step of F_d (t = 5 s)', _step_spike),
    ],
    'const_ramp': [
        CONVERGES,
        Observation('force converges to F_d (constant position)', _force_tracks(0.5)),
        Observation('force spike at first impact', _impact_spike),
    ],
    'const_sine': [
        CONVERGES,
        Observation('force converges to F_d (constant position)', _force_tracks(0.5)),
        Observation('force spike at first impact', _impact_spike),
    ],
    'circle_step': [
        CONVERGES,
        Observation('force stays close to F_d on the circle', _force_tracks(2.0)),
        Observation('force spike at first impact', _impact_spike),
        Observation('spike at the step of F_d (t = 5 s)', _step_spike),
    ],
    'circle_ramp': [
        CONVERGES,
        Observation('force stays close to F_d on the circle', _force_tracks(2.0)),
        Observation('force spike at first impact', _impact_spike),
    ],
    'circle_sine': [
        CONVERGES,
        Observation('force stays close to F_d on the circle', _force_tracks(2.0)),
        Observation('force spike at first impact', _impact_spike),
    ],
    'circle_zero_force': [CONVERGES, Observation('zero F_d: y uncontrolled, never reaches the wall', _never_contacts)],
    'position_exact': [CONVERGES, Observation('exact wall: force small, not controlled', _exact_force_small)],
    'position_wall_closer': [
        CONVERGES,
        Observation('wall 0.5 % closer than believed: never contacts', _never_contacts),
    ],
    'position_wall_farther': [Observation('reference 0.5 % beyond the wall: excessive force', _presses_harder)],
}


def check_scenario(name: str, metrics: Metrics, ts: np.ndarray, scenario: Scenario) -> list[tuple[str, bool, str]]:
    return [(o.text, *o.check(metrics, ts, scenario)) for o in OBSERVATIONS.get(name, [])]


def _arm_points(model: ArmModel, data: Any, q: np.ndarray) -> np.ndarray:
    """Base, every joint origin and the flange at configuration q (world frame)."""
    import pinocchio as pin

    pin.forwardKinematics(model.model, data, q)
    pin.updateFramePlacements(model.model, data)
    pts = [np.zeros(3)] + [data.oMi[j].translation.copy() for j in range(1, model.model.njoints)]
    pts.append(data.oMf[model.flange_frame_id].translation.copy())
    return np.array(pts)


def _draw_arm(ax: Any, model: ArmModel, data: Any, ts: np.ndarray, k: int, alpha: float = 1.0) -> None:
    """The follower arm at sample k and, in contact, the force on the wall as a red arrow."""
    pts = _arm_points(model, data, ts[k, COL['q1'] : COL['q1'] + 6])
    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], '-o', color='tab:blue', alpha=alpha, lw=3, ms=3)
    f = ts[k, COL['fx'] : COL['fx'] + 3]
    if np.linalg.norm(f) > CONTACT_THRESHOLD_N:
        tip = pts[-1]
        ax.quiver(tip[0], tip[1], tip[2], *(f / 40.0), color='tab:red', lw=2)


def _draw_scene(ax: Any, scenario: Scenario, ts: np.ndarray) -> None:
    """The wall plane, the leader's path and the fixed view of Figure 5.1."""
    xx, zz = np.meshgrid(np.linspace(-0.5, 0.5, 2), np.linspace(0.0, 1.6, 2))
    ax.plot_surface(xx, np.full_like(xx, scenario.wall.offset), zz, alpha=0.15, color='gray')
    lead = ts[:, COL['xl'] : COL['xl'] + 3]
    ax.plot(lead[:, 0], lead[:, 1], lead[:, 2], 'k--', lw=1, label="leader's path")
    ax.set_xlim(-0.8, 0.8)
    ax.set_ylim(-0.2, 1.2)
    ax.set_zlim(0.0, 1.6)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.view_init(elev=20, azim=-35)


def _animate_system(scenario: Scenario, ts: np.ndarray, model: ArmModel, data: Any, gif: Path) -> None:
    """The arm moving through the run, about 80 frames at 10 fps."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    t = ts[:, COL['t']]
    fig = plt.figure(figsize=(5, 4.5))
    ax = fig.add_subplot(projection='3d')
    frames = list(range(0, len(t), max(1, len(t) // 80)))

    def update(k: int) -> list[Any]:
        ax.cla()
        _draw_scene(ax, scenario, ts)
        _draw_arm(ax, model, data, ts, k)
        ax.set_title(f'{scenario.name}  t = {t[k]:.1f} s')
        return []

    FuncAnimation(fig, update, frames=frames).save(gif, writer=PillowWriter(fps=10), dpi=60)
    plt.close(fig)


def draw_system(
    scenario: Scenario,
    ts: np.ndarray,
    path: Path,
    times: tuple[float, ...] = (0.0, 0.5, 3.0, 6.0),
    gif: Path | None = None,
) -> None:
    """Figure 5.1 style: the arm drawn from its kinematics at a few instants, the wall, the leader's
    path and the force arrow."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    model = ArmModel(scenario.robot)
    data = model.new_data()
    t = ts[:, COL['t']]
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection='3d')
    _draw_scene(ax, scenario, ts)
    ks = [int(np.argmin(np.abs(t - ti))) for ti in times]
    for i, k in enumerate(ks):
        _draw_arm(ax, model, data, ts, k, alpha=0.3 + 0.7 * (i + 1) / len(ks))
    ax.set_title(
        f'{scenario.name}: follower at t = {", ".join(f"{t[k]:.1f}" for k in ks)} s; '
        'wall y = 0.8 m; red: force on the wall'
    )
    ax.legend(loc='upper left')
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    if gif is not None:
        _animate_system(scenario, ts, model, data, gif)


def _copy_small(src: Path, dst: Path) -> None:
    """Copy a PNG as a 64-colour palette image (the committed report stays small)."""
    from PIL import Image

    with Image.open(src) as im:
        im.convert('RGB').quantize(colors=64).save(dst, optimize=True)


def _fmt(v: Any) -> str:
    if v is None:
        return '–'
    if isinstance(v, float):
        return f'{v:.3g}'
    return str(v)


Row = tuple[str, str, Metrics, bool, list[tuple[str, bool, str]]]


def _scenario_section(name: str, run: Path, img: Path) -> tuple[Row, str]:
    """One scenario: its summary row and its section (checks and figures; figures copied into ``img``)."""
    metrics = json.loads((run / 'metrics.json').read_text())
    ts = read_timeseries_csv(run / 'timeseries.csv')
    scenario = load_scenario(run / 'scenario.yaml')
    checks = check_scenario(name, metrics, ts, scenario)
    passed = all(ok for _, ok, _ in checks)
    figures = []
    for png in ('errors_force.png', 'path_xyz.png'):
        if (run / 'plots' / png).exists():
            _copy_small(run / 'plots' / png, img / f'{name}_{png}')
            figures.append(f'![{name} {png}](img/{name}_{png})')
    lines = [
        f'## {name} (thesis Fig. {scenario.thesis_figure})',
        '',
        scenario.description,
        '',
        '| thesis observation | result | evidence |',
        '|---|---|---|',
    ]
    lines += [f'| {text} | {"PASS" if ok else "FAIL"} | {why} |' for text, ok, why in checks]
    lines += ['', *figures, '']
    return (name, scenario.thesis_figure, metrics, passed, checks), '\n'.join(lines)


def _system_figure(run: Path, img: Path, animation: bool = True) -> list[str]:
    """The Figure 5.1-style drawing of ``run`` (circle_step) and its caption (``animation``: and the GIF);
    nothing if it was not run."""
    if not run.exists():
        return []
    draw_system(
        load_scenario(run / 'scenario.yaml'),
        read_timeseries_csv(run / 'timeseries.csv'),
        img / 'system.png',
        gif=img / 'system.gif' if animation else None,
    )
    caption = (
        '*The follower arm of `circle_step` drawn from its kinematics at four instants (darker = later), '
        "the wall y = 0.8 m, the leader's path and the force on the wall (red)."
    )
    caption += ' [Animation](img/system.gif).*' if animation else '*'
    return ['![the system: follower arm, wall, leader path, force](img/system.png)', '', caption, '']


def _summary_table(rows: list[Row], modes: set[str]) -> list[str]:
    """Provenance line, one row of figures and pass/fail per scenario, and the known differences."""
    lines = [
        f'Generated by `make report` (`scripts/run_all.py --all`), mode: {", ".join(sorted(modes))}. '
        "Pass/fail marks are computed from each run's metrics by `hybrid_analysis/report.py`.",
        '',
        '| scenario | fig. | observations | rms pos m | rms orient rad | force rms N | peak F N | '
        'first contact s | impact peak N | dropped | RTF |',
        '|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for name, fig_no, m, passed, checks in rows:
        mark = f'{"PASS" if passed else "FAIL"} ({sum(ok for _, ok, _ in checks)}/{len(checks)})'
        lines.append(
            f'| {name} | {fig_no} | {mark} | {_fmt(m["rms_position_error_m"])} | '
            f'{_fmt(m["rms_orientation_error_rad"])} | {_fmt(m["force_error_rms_N"])} | '
            f'{_fmt(m["peak_force_N"])} | {_fmt(m["first_contact_time_s"])} | '
            f'{_fmt(m["peak_impact_force_N"])} | {m["dropped_messages"]} | {_fmt(m["real_time_factor"])} |'
        )
    return lines + [
        '',
        'Known differences from the thesis: first contact at ≈ 0.4 s rather than ≈ 2 s (the approach '
        'speed w K_fp F_d / K_fd depends on the mobility w, i.e. on the COM directions and IK branch the '
        'thesis does not state); the pure-position scenarios use the spring–damper wall (the repulsive '
        'field reaches 50 mm in front of the wall, so a 4 mm offset cannot lose contact with it).',
        '',
    ]


def write_report(runs_dir: Path, out_dir: Path = REPORT_DIR, animation: bool = True) -> Path:
    """Build ``out_dir/index.md`` (+ images) from a ``run_all.py --all`` folder; ``animation``: with
    ``img/system.gif`` (80 frames of the 3-D drawing: most of the report's time)."""
    img = out_dir / 'img'
    img.mkdir(parents=True, exist_ok=True)
    names = [n for n in OBSERVATIONS if (runs_dir / n / 'metrics.json').exists()]
    rows, sections = [], []
    for name in names:
        row, section = _scenario_section(name, runs_dir / name, img)
        rows.append(row)
        sections.append(section)
    header = ['# Chapter 5 of the thesis, reproduced through the ROS 2 node graph', '']
    header += _system_figure(runs_dir / 'circle_step', img, animation)
    modes = {row[2]['mode'] for row in rows}
    header += _summary_table(rows, modes)
    index = out_dir / 'index.md'
    index.write_text('\n'.join(header) + '\n' + '\n'.join(sections))
    return index


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description='Write report/index.md from a run_all.py --all folder.')
    p.add_argument('runs_dir', type=Path)
    p.add_argument('--out', type=Path, default=REPORT_DIR)
    args = p.parse_args(argv)
    print(write_report(args.runs_dir, args.out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
