"""The stable region of the sampled force axis over (K_fp, k): the spectral-radius grid and its figure."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hybrid_analysis.stability.model import (
    DEFAULT_PERIOD,
    THESIS_KFD,
    THESIS_KFP,
    force_axis_discrete_matrix,
    plant_discretisation,
    spectral_radius,
)
from hybrid_analysis.stability.wall import DEFAULT_DAMPING, DEFAULT_STIFFNESS


def stability_region_grid(
    w: float, kfd: float, damping: float, period: float, delay_steps: int, kfp_values: np.ndarray, k_values: np.ndarray
) -> np.ndarray:
    """Spectral radius on a (k, K_fp) grid: out[i, j] for k_values[i], kfp_values[j]."""
    out = np.empty((len(k_values), len(kfp_values)))
    for i, k in enumerate(k_values):
        plant = plant_discretisation(w, k, damping, period)
        for j, kfp in enumerate(kfp_values):
            out[i, j] = spectral_radius(
                force_axis_discrete_matrix(w, kfp, kfd, k, damping, period, delay_steps, plant=plant)
            )
    return out


def plot_stability_region(
    path: str,
    w: float,
    kfd: float = THESIS_KFD,
    damping: float = DEFAULT_DAMPING,
    period: float = DEFAULT_PERIOD,
    delays: Sequence[int] = (0, 1),
    point: tuple[float, float] = (THESIS_KFP, DEFAULT_STIFFNESS),
    extra_points: Sequence[tuple[float, float, str]] = (),
    resolution: int = 90,
) -> None:
    """PNG of the stable region over log K_fp x log k (one boundary per delay), thesis point marked."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    kfp_values = np.geomspace(0.1, 1000.0, resolution)
    k_values = np.geomspace(1e2, 1e7, resolution)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    styles = ['-', '--', ':', '-.']
    colours = ['tab:blue', 'tab:red', 'tab:green', 'tab:purple']
    for n, delay in enumerate(delays):
        rho = stability_region_grid(w, kfd, damping, period, delay, kfp_values, k_values)
        if n == 0:
            ax.contourf(kfp_values, k_values, (rho < 1.0).astype(float), levels=[0.5, 1.5], colors=['#d8ecd8'])
        ax.contour(kfp_values, k_values, rho, levels=[1.0], colors=colours[n % 4], linestyles=styles[n % 4])
        ax.plot([], [], color=colours[n % 4], linestyle=styles[n % 4], label=f'|z|max = 1, delay {delay} step(s)')
    ax.plot(*point, 'k*', markersize=12, label=f'thesis K_fp = {point[0]:g}, k = {point[1]:g} N/m')
    for kfp, k, label in extra_points:
        ax.plot(kfp, k, 'kx', markersize=9)
        ax.annotate(label, (kfp, k), textcoords='offset points', xytext=(6, 4), fontsize=8)
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('force gain $K_{fp}$ (y axis)')
    ax.set_ylabel('wall stiffness k [N/m]')
    ax.set_title(
        f'Sampled force axis: stable region (shaded, delay {delays[0]})\n'
        f'w = {w:.4f} 1/kg, K_fd = {kfd:g}, d = {damping:g} N s/m, T = {period * 1e3:g} ms',
        fontsize=10,
    )
    ax.grid(True, which='both', alpha=0.25)
    ax.legend(loc='lower left', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
