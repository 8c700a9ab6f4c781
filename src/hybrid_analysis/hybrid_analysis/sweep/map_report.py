"""The stability map's figure (simulated verdicts over the predicted region) and its markdown summary."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_analysis.stability import force_axis_discrete_matrix, max_stable_stiffness, plant_discretisation
from hybrid_analysis.stability import spectral_radius as radius_of
from hybrid_analysis.sweep import stability_map as sm

Record = dict[str, Any]

FINE_POINTS = 90
"""Points per axis of the predicted-region background of each panel."""

TABLE_KFPS = (2.0, 5.0, 10.0, 20.0)
"""K_fp rows of the k_max table (the grid value nearest to each; 10 is the thesis's)."""

LISTED_DISAGREEMENTS = 40
"""At most this many disagreeing cases are listed in the markdown."""


def _ok(records: Sequence[Record]) -> list[Record]:
    return [r for r in records if r.get('status') == 'ok']


def summarise(records: Sequence[Record]) -> list[dict[str, Any]]:
    """Per (law, delay): cases, errors, simulated stable, predicted stable and the disagreements."""
    rows = []
    keys = sorted({(r['case']['controller'], r['case']['delay_steps']) for r in records}, key=lambda x: (x[0], x[1]))
    for controller, delay in keys:
        group = [r for r in records if (r['case']['controller'], r['case']['delay_steps']) == (controller, delay)]
        ok = _ok(group)
        disagree = sum(r['simulated_stable'] != r['predicted_stable'] for r in ok)
        rows.append(
            {
                'controller': controller,
                'delay_steps': delay,
                'cases': len(group),
                'errors': len(group) - len(ok),
                'simulated_stable': sum(r['simulated_stable'] for r in ok),
                'predicted_stable': sum(r['predicted_stable'] for r in ok),
                'disagree': disagree,
                'disagree_pct': 100.0 * disagree / len(ok) if ok else math.nan,
            }
        )
    return rows


def _mobility_of_k(ok: Sequence[Record]) -> tuple[np.ndarray, np.ndarray]:
    """(log10 k, w) of the cases (w depends on the pose only, hence on k through δ* = F/k)."""
    pairs = sorted({(r['stiffness'], r['w']) for r in ok})
    return np.log10([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def predicted_grid(ok: Sequence[Record], delay: int, kfps: np.ndarray, ks: np.ndarray) -> np.ndarray:
    """Spectral radius of the tool's model on the fine (K_fp, k) grid (rows k), w interpolated in log k."""
    logk, w_of = _mobility_of_k(ok)
    ref = ok[0]
    out = np.empty((ks.size, kfps.size))
    for i, k in enumerate(ks):
        w = float(np.interp(math.log10(k), logk, w_of))
        plant = plant_discretisation(w, k, ref['damping'], ref['period'])
        for j, kfp in enumerate(kfps):
            m = force_axis_discrete_matrix(w, kfp, ref['kfd'], k, ref['damping'], ref['period'], delay, plant=plant)
            out[i, j] = radius_of(m)
    return out


def plot_map(records: Sequence[Record], path: Path) -> Path:
    """One row per law, one panel per delay: the predicted stable region (spectral radius < 1, shaded; its
    boundary black) and every case's simulated verdict (o stable, x unstable, square = disagreement)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

    ok = _ok(records)
    controllers = sorted({r['case']['controller'] for r in ok}, key=lambda c: (c != 'hybrid_thesis', c))
    delays = sorted({r['case']['delay_steps'] for r in ok})
    fig, axes = plt.subplots(
        len(controllers), len(delays), figsize=(4.2 * len(delays), 3.8 * len(controllers)), squeeze=False
    )
    for row, controller in enumerate(controllers):
        for col, delay in enumerate(delays):
            ax = axes[row][col]
            group = [r for r in ok if r['case']['controller'] == controller and r['case']['delay_steps'] == delay]
            kfp_all, k_all = [r['kfp'] for r in group], [r['stiffness'] for r in group]
            kfps = np.geomspace(min(kfp_all), max(kfp_all), FINE_POINTS)
            ks = np.geomspace(min(k_all), max(k_all), FINE_POINTS)
            rho = predicted_grid(group, delay, kfps, ks)
            ax.contourf(kfps, ks, rho < 1.0, levels=[-0.5, 0.5, 1.5], colors=['#f6d5d5', '#d7efd7'])
            ax.contour(kfps, ks, rho, levels=[1.0], colors='k', linewidths=1.2)
            for stable, marker, color in ((True, 'o', 'tab:green'), (False, 'x', 'tab:red')):
                pts = [r for r in group if r['simulated_stable'] == stable]
                ax.scatter([r['kfp'] for r in pts], [r['stiffness'] for r in pts], s=9, marker=marker, c=color)
            bad = [r for r in group if r['simulated_stable'] != r['predicted_stable']]
            ax.scatter(
                [r['kfp'] for r in bad],
                [r['stiffness'] for r in bad],
                s=40,
                marker='s',
                facecolors='none',
                edgecolors='k',
                linewidths=0.8,
            )
            ax.set(xscale='log', yscale='log', xlabel='K_fp (normal axis)', ylabel='wall stiffness k [N/m]')
            ax.xaxis.set_major_locator(FixedLocator([v for v in (1, 2, 5, 10, 20, 50) if kfps[0] <= v <= kfps[-1]]))
            ax.xaxis.set_major_formatter(ScalarFormatter())
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_title(f'{controller}, force delay {delay}: {len(bad)}/{len(group)} disagree', fontsize=9)
    title = 'Force-axis stability: simulated (o stable, x unstable) vs predicted (shaded stable, black ρ = 1)'
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _nearest(values: Sequence[float], target: float) -> float:
    """The value nearest ``target`` in log scale."""
    return min(values, key=lambda v: abs(math.log(v / target)))


def kmax_table(records: Sequence[Record]) -> list[dict[str, Any]]:
    """Per law, delay and K_fp of :data:`TABLE_KFPS` (nearest grid value): the tool's k_max at the nominal
    w and the simulated one (largest grid k below the first simulated-unstable k; None if all stable)."""
    ok = _ok(records)
    rows = []
    for controller, delay in sorted({(r['case']['controller'], r['case']['delay_steps']) for r in ok}):
        group = [r for r in ok if r['case']['controller'] == controller and r['case']['delay_steps'] == delay]
        grid_kfps = sorted({r['kfp'] for r in group})
        for target in TABLE_KFPS:
            kfp = _nearest(grid_kfps, target)
            line = sorted((r for r in group if r['kfp'] == kfp), key=lambda r: r['stiffness'])
            first_bad = next((i for i, r in enumerate(line) if not r['simulated_stable']), None)
            sim_kmax = None if first_bad is None else (line[first_bad - 1]['stiffness'] if first_bad else 0.0)
            ref = min(line, key=lambda r: abs(math.log(r['stiffness'] / 1e4)))
            pred = max_stable_stiffness(ref['w'], kfp, ref['kfd'], ref['damping'], ref['period'], delay)
            rows.append(
                {
                    'controller': controller,
                    'delay_steps': delay,
                    'kfp': kfp,
                    'predicted_k_max': pred,
                    'simulated_k_max': sim_kmax,
                    'grid_k_max': line[-1]['stiffness'],
                }
            )
    return rows


def _link(image: Path, folder: Path) -> str:
    return image.relative_to(folder).as_posix() if image.is_relative_to(folder) else str(image)


def _k(v: float | None, top: float) -> str:
    if v is None:
        return f'> {top:.3g}'
    return '0 (none stable)' if v == 0 else f'{v:.3g}'


def _rule_text(duration: float) -> str:
    window = min(sm.VERDICT_WINDOW_S, 0.5 * duration)
    return (
        f'stable iff the run stayed finite, the contact was never lost in the last {window:g} s (F > 0 at every '
        f'sample), and the force-error envelope max |F - F_d| over the last {window / 2:g} s is below '
        f'{sm.DECAY_RATIO:g} x the one over the {window / 2:g} s before (decaying) or below '
        f'{sm.CONVERGED_TOLERANCE:g} x F_d (converged)'
    )


def _header(records: Sequence[Record], ok: Sequence[Record], image_link: str, info: dict[str, Any]) -> list[str]:
    thesis = [r for r in ok if r['case']['controller'] == 'hybrid_thesis']
    thesis_bad = sum(r['simulated_stable'] != r['predicted_stable'] for r in thesis)
    kfps, ks = sorted({r['kfp'] for r in ok}), sorted({r['stiffness'] for r in ok})
    delays = sorted({r['case']['delay_steps'] for r in ok})
    ref = ok[0]
    return [
        '# Simulated stability map of the force axis',
        '',
        f'Generated by `{info.get("command", "python scripts/sweep.py")}` ({len(records)} cases, '
        f'{info.get("where", "")}; {info.get("computed", "?")} computed, {info.get("cached", "?")} '
        f'from the cache, {info.get("wall_s", math.nan):.0f} s). Engine, cache and options: docs/sweeps.md.',
        '',
        f'![stability map]({image_link})',
        '',
        f'**Agreement (hybrid_thesis): simulation and prediction disagree on {thesis_bad} of {len(thesis)} cases '
        f'({100.0 * thesis_bad / max(len(thesis), 1):.1f} %).**',
        '',
        '## Cases',
        '',
        f'Each case is `{sm.BASE_SCENARIO}` as a constant-force contact test: start {sm.APPROACH_GAP_M * 1000:g} mm '
        f'in front of a spring–damper wall (k below, d = {ref["damping"]:g} N s/m), constant F_d = '
        f'{ref["force"]:g} N, K_fp on the wall normal from the grid (K_fd = {ref["kfd"]:g} 1/s, the other gains '
        f'Table A.3), the F/T reading `sensor.delay_steps` periods old, {ref["duration"]:g} s headless (thesis '
        f'plant, {ref["period"] * 1000:g} ms period). Grid: {len(kfps)} K_fp log-spaced {kfps[0]:g}..{kfps[-1]:g} '
        f'× {len(ks)} k log-spaced {ks[0]:g}..{ks[-1]:g} N/m × delays {delays}.',
        '',
        f'- Simulated verdict (on the force the controller measured): {_rule_text(ref["duration"])}.',
        '- Predicted: the stability tool (`hybrid_analysis.stability.force_axis_discrete_matrix`, force D periods '
        "old, state current) at the case's operating point: w = n^T W n at the contact configuration of F_d "
        "on that wall, the case's K_fp, k, d; stable iff spectral radius < 1. For a law other than "
        "hybrid_thesis this is the *thesis law's* prediction: its disagreements show where the law differs.",
        '- A disagreement marked *contact lost at the end* is a loop the linear model calls (slowly) stable that '
        'bounced off the unilateral wall after the impact: the model is linear about the contact equilibrium, '
        'the wall is not.',
    ]


def _agreement(records: Sequence[Record]) -> list[str]:
    lines = [
        '',
        '## Agreement per law and delay',
        '',
        '| law | delay [periods] | cases | errors | simulated stable | predicted stable | disagree | share |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for r in summarise(records):
        lines.append(
            f'| {r["controller"]} | {r["delay_steps"]} | {r["cases"]} | {r["errors"]} | {r["simulated_stable"]} | '
            f'{r["predicted_stable"]} | {r["disagree"]} | {r["disagree_pct"]:.1f} % |'
        )
    lines += [
        '',
        '## Largest stable wall stiffness k_max [N/m]',
        '',
        'Predicted: `max_stable_stiffness` at the w of the case nearest k = 1e4 N/m. Simulated: the largest '
        'grid k below the first simulated-unstable one on that K_fp line.',
        '',
        '| law | delay | K_fp | predicted k_max | simulated k_max (grid) |',
        '|---|---|---|---|---|',
    ]
    for r in kmax_table(records):
        lines.append(
            f'| {r["controller"]} | {r["delay_steps"]} | {r["kfp"]:g} | {_k(r["predicted_k_max"], 1e12)} | '
            f'{_k(r["simulated_k_max"], r["grid_k_max"])} |'
        )
    return lines


def _disagreements(records: Sequence[Record], ok: Sequence[Record]) -> list[str]:
    bad = [r for r in ok if r['simulated_stable'] != r['predicted_stable']]
    lines = [
        '',
        f'## Disagreements ({len(bad)}; the {LISTED_DISAGREEMENTS} nearest the boundary listed)',
        '',
        '| law | delay | K_fp | k [N/m] | spectral radius | simulated | verdict |',
        '|---|---|---|---|---|---|---|',
    ]
    for r in sorted(bad, key=lambda r: abs(r['predicted_radius'] - 1.0))[:LISTED_DISAGREEMENTS]:
        lines.append(
            f'| {r["case"]["controller"]} | {r["case"]["delay_steps"]} | {r["kfp"]:g} | {r["stiffness"]:g} | '
            f'{r["predicted_radius"]:.4f} | {"stable" if r["simulated_stable"] else "unstable"} | '
            f'{r["simulated"]["verdict"]} |'
        )
    errors = [r for r in records if r.get('status') != 'ok']
    if errors:
        lines += ['', f'## Errors ({len(errors)})', '']
        lines += [f'- {r.get("case")}: {r.get("reason")}' for r in errors[:20]]
    return lines


def write_summary(records: Sequence[Record], path: Path, image: Path, run_info: dict[str, Any]) -> Path:
    """``stability_map.md``: the grid, the rules, the agreement per law and delay, k_max, the disagreements.

    ValueError if no case gave a result (nothing to summarise)."""
    ok = _ok(records)
    if not ok:
        raise ValueError('write_summary: no case gave a result')
    lines = _header(records, ok, _link(image, path.parent), run_info)
    lines += _agreement(records) + _disagreements(records, ok)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join(lines) + '\n')
    return path
