"""The comparison's figures: normal force and tangential error on the default scenario, the normal force under
the perturbations that change the contact most, and the map of the normal-force error over all cases."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hybrid_analysis.analysis import SETTLING_TIME_S
from hybrid_analysis.comparison.cases import CONTROLLER_ORDER, Case

PERTURBATION_PICKS = ('wall_k1e5', 'wall_far_5mm', 'noise_1N_lpf', 'friction_0.3')
"""The cases of ``force_perturbations.png`` (the families that change the contact most)."""

DPI = 72
"""Resolution of every comparison figure (the committed report stays small)."""

Records = dict[tuple[str, str], dict[str, Any]]


class _Style:
    """One colour per law (fixed by :data:`CONTROLLER_ORDER`) and the legend handles."""

    def __init__(self, controllers: list[str]) -> None:
        import matplotlib.lines
        import matplotlib.pyplot as plt

        palette = plt.get_cmap('tab10')
        self.color = {c: palette(CONTROLLER_ORDER.index(c) if c in CONTROLLER_ORDER else 9) for c in controllers}
        self.handles = [matplotlib.lines.Line2D([], [], color=self.color[c], label=c) for c in controllers]
        self.handles.append(matplotlib.lines.Line2D([], [], color='k', ls='--', label='$F_d$'))


def _series(by: Records, case: str, controller: str) -> dict[str, Any] | None:
    r = by.get((case, controller))
    return None if r is None or 'series' not in r else r['series']


def _save(fig: Any, path: Path) -> str:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path.name


def _force_sync_figure(by: Records, controllers: list[str], nominal: str, style: _Style, img_dir: Path) -> str:
    """1. normal force and tangential error on the default scenario."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for c in controllers:
        s = _series(by, nominal, c)
        if s is None:
            continue
        t = np.array(s['t'], dtype=float)
        axes[0].plot(t, np.array(s['f_n'], dtype=float), lw=0.9, color=style.color[c])
        axes[1].semilogy(t, np.maximum(np.array(s['e_tan'], dtype=float), 1e-7), lw=0.9, color=style.color[c])
    s = _series(by, nominal, controllers[0])
    if s is not None:
        axes[0].plot(s['t'], s['f_d'], 'k--', lw=1.0)
    axes[0].set_ylim(-2, 60)
    axes[0].set_ylabel('normal force $F_y$ [N]')
    axes[1].set_ylabel('tangential sync error\n$|X_l - X|_{xz}$ [m]')
    axes[1].set_xlabel('t [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(handles=style.handles, fontsize=7, ncol=4, loc='upper left')
    fig.suptitle(f'{nominal}: all controllers')
    fig.tight_layout()
    return _save(fig, img_dir / f'force_sync_{nominal}.png')


def _perturbation_figure(
    by: Records, controllers: list[str], cases: list[Case], picks: list[str], style: _Style, img_dir: Path
) -> str:
    """2. normal force in the perturbation families that change the contact most."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(picks), 1, figsize=(8, 2.2 * len(picks)), sharex=True, squeeze=False)
    for ax, case in zip(axes[:, 0], picks, strict=True):
        for c in controllers:
            s = _series(by, case, c)
            if s is not None:
                ax.plot(s['t'], np.array(s['f_n'], dtype=float), lw=0.8, color=style.color[c])
        s = _series(by, case, controllers[0])
        if s is not None:
            ax.plot(s['t'], s['f_d'], 'k--', lw=1.0)
        ax.set_ylim(-2, 60)
        ax.set_ylabel('$F_y$ [N]')
        missing = [c for c in controllers if _series(by, case, c) is None]
        ax.set_title(
            next(cs.label for cs in cases if cs.name == case)
            + (f' (diverged: {", ".join(missing)})' if missing else ''),
            fontsize=9,
        )
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(handles=style.handles, fontsize=7, ncol=4, loc='upper left')
    axes[-1, 0].set_xlabel('t [s]')
    fig.tight_layout()
    return _save(fig, img_dir / 'force_perturbations.png')


def _error_map_figure(by: Records, controllers: list[str], cases: list[Case], img_dir: Path) -> str:
    """3. heat map: normal-force RMS error, all cases x controllers (grey = unstable)."""
    import matplotlib.pyplot as plt

    data = np.full((len(cases), len(controllers)), np.nan)
    for i, case in enumerate(cases):
        for j, c in enumerate(controllers):
            m = (by.get((case.name, c)) or {}).get('metrics', {})
            if m.get('stable') and m.get('normal_force_rms_error_N') is not None:
                data[i, j] = m['normal_force_rms_error_N']
    fig, ax = plt.subplots(figsize=(8, 0.32 * len(cases) + 1.5))
    cmap = plt.get_cmap('viridis').copy()
    cmap.set_bad('0.75')
    im = ax.imshow(np.log10(np.maximum(data, 1e-3)), aspect='auto', cmap=cmap, vmin=-2, vmax=1.5)
    ax.set_xticks(range(len(controllers)), controllers, rotation=30, ha='right', fontsize=8)
    ax.set_yticks(range(len(cases)), [c.name for c in cases], fontsize=8)
    for i in range(len(cases)):
        for j in range(len(controllers)):
            txt = '✗' if np.isnan(data[i, j]) else f'{data[i, j]:.2g}'
            ax.text(j, i, txt, ha='center', va='center', fontsize=6, color='w' if not np.isnan(data[i, j]) else 'k')
    fig.colorbar(im, ax=ax, label='log10 normal-force RMS error [N]')
    ax.set_title(f'normal-force RMS error after {SETTLING_TIME_S:g} s (grey ✗: unstable)', fontsize=9)
    fig.tight_layout()
    return _save(fig, img_dir / 'force_error_map.png')


def plot_comparison(
    records: list[dict[str, Any]], controllers: list[str], img_dir: Path, cases: list[Case]
) -> list[str]:
    """Write the figures into ``img_dir``; their file names, in the order the report shows them."""
    import matplotlib

    matplotlib.use('Agg')

    img_dir.mkdir(parents=True, exist_ok=True)
    by = {(r['case'], r['controller']): r for r in records}
    case_names = [c.name for c in cases]
    nominal = 'circle_step' if 'circle_step' in case_names else case_names[0]
    style = _Style(controllers)
    names = [_force_sync_figure(by, controllers, nominal, style, img_dir)]
    picks = [c for c in PERTURBATION_PICKS if c in case_names]
    if picks:
        names.append(_perturbation_figure(by, controllers, cases, picks, style, img_dir))
    if len(cases) > 2:
        names.append(_error_map_figure(by, controllers, cases, img_dir))
    return names
