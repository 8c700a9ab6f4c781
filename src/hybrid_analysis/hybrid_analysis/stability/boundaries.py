"""Stability boundaries of the sampled force axis: largest stable wall stiffness, operating force, gain margin.

Each is the first crossing of spectral radius 1 (:func:`~hybrid_analysis.stability.model.spectral_radius`
of the closed-loop matrix), found on a log grid and refined by bisection in log scale.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from hybrid_analysis.stability.model import (
    DEFAULT_PERIOD,
    check_delay,
    check_positive,
    force_axis_discrete_matrix,
    spectral_radius,
)
from hybrid_analysis.stability.wall import DEFAULT_RHO0, DEFAULT_RHO_MIN, repulsive_linearisation


def _rho(w: float, kfp: float, kfd: float, k: float, d: float, period: float, delay: int, delay_state: bool) -> float:
    return spectral_radius(force_axis_discrete_matrix(w, kfp, kfd, k, d, period, delay, delay_state))


def _first_crossing(
    fn: Callable[[float], float], lo: float, hi: float, points: int = 400, iterations: int = 80
) -> float | None:
    """Smallest x in [lo, hi] (log-spaced scan, then bisection in log x) with fn(x) >= 1.

    None if fn < 1 on the whole scan; ``lo`` itself if fn(lo) >= 1.
    """
    grid = np.geomspace(lo, hi, points)
    prev = grid[0]
    if fn(prev) >= 1.0:
        return lo
    for x in grid[1:]:
        if fn(x) >= 1.0:
            a, b = math.log(prev), math.log(x)
            for _ in range(iterations):
                m = 0.5 * (a + b)
                if fn(math.exp(m)) >= 1.0:
                    b = m
                else:
                    a = m
            return math.exp(0.5 * (a + b))
        prev = x
    return None


def max_stable_stiffness(
    w: float,
    kfp: float,
    kfd: float,
    damping: float = 0.0,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    delay_state: bool = False,
    k_lo: float = 1e-3,
    k_hi: float = 1e12,
) -> float | None:
    """Largest wall stiffness k [N/m] for which the sampled force axis is stable (spectral radius < 1).

    The stable set of k, starting from k -> 0+, is scanned on a log grid and its first boundary is
    refined by bisection, so the result is the edge of the connected stable interval (0, k_max).
    None if no instability is found up to ``k_hi``; 0.0 if the loop is unstable already at ``k_lo``
    (e.g. wall damping fed back with a delay: see docs/stability.md).
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = check_positive(kfp, 'kfp'), check_positive(kfd, 'kfd')
    d = check_positive(damping, 'damping', allow_zero=True)
    period = check_positive(period, 'period')
    delay = check_delay(delay_steps)
    if not 0 < k_lo < k_hi:
        raise ValueError(f'max_stable_stiffness: expected 0 < k_lo < k_hi, got {k_lo}, {k_hi}')
    kmax = _first_crossing(lambda k: _rho(w, kfp, kfd, k, d, period, delay, delay_state), k_lo, k_hi)
    return 0.0 if kmax == k_lo else kmax


def approximate_max_stiffness(
    w: float, kfp: float, kfd: float, damping: float = 0.0, period: float = DEFAULT_PERIOD
) -> float:
    """Rule of thumb for the delay-free sampled loop: k_max ≈ 2 (K_fd / (w (K_fp - 1)) + d) / T.

    Derivation: the wall's own spring w k and damper w d act continuously (and passively); what is
    sampled is the *net* force feedback w (K_fp - 1)(k δ + d ẏ) (error term minus the held J^T F
    feed-forward) plus K_fd ẏ. For √(wk) T small this is a double integrator under a ZOH PD with
    k_p = w (K_fp - 1) k, k_d = K_fd + w (K_fp - 1) d, whose Jury condition k_p T / 2 < k_d gives the
    formula. Infinite for K_fp <= 1 (no net sampled stiffness feedback). Within ~10 % of
    :func:`max_stable_stiffness` for the thesis's gains (test_stability.py).
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = check_positive(kfp, 'kfp'), check_positive(kfd, 'kfd')
    d = check_positive(damping, 'damping', allow_zero=True)
    period = check_positive(period, 'period')
    if kfp <= 1.0:
        return math.inf
    return 2.0 * (kfd / (w * (kfp - 1.0)) + d) / period


def max_stable_force(
    w: float,
    kfp: float,
    kfd: float,
    eta: float,
    rho0: float = DEFAULT_RHO0,
    rho_min: float = DEFAULT_RHO_MIN,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    delay_state: bool = False,
    f_hi: float = 1e4,
) -> float | None:
    """Largest operating force [N] at which the repulsive field's linearisation is still stable.

    k_loc grows monotonically with the force (the equilibrium moves toward the wall), so the
    stable operating forces form an interval (0, F_max) with k_loc(F_max) = k_max (d = 0). None if
    stable up to ``f_hi``.
    """
    kmax = max_stable_stiffness(w, kfp, kfd, 0.0, period, delay_steps, delay_state)
    if kmax is None:
        return None
    lo, hi = 1e-6, float(f_hi)
    if repulsive_linearisation(hi, eta, rho0, rho_min)[1] < kmax:
        return None
    if repulsive_linearisation(lo, eta, rho0, rho_min)[1] >= kmax:
        return 0.0
    for _ in range(100):
        mid = math.sqrt(lo * hi)
        if repulsive_linearisation(mid, eta, rho0, rho_min)[1] < kmax:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def gain_margin(
    w: float,
    kfp: float,
    kfd: float,
    stiffness: float,
    damping: float = 0.0,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    delay_state: bool = False,
    factor_hi: float = 1e6,
) -> float | None:
    """Factor g by which K_fp can be multiplied before the sampled force axis becomes unstable.

    g < 1 means the given point is already unstable (then g is the factor to *reduce* K_fp by to
    regain stability, searched downward). None if no boundary is found below ``factor_hi``.
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = check_positive(kfp, 'kfp'), check_positive(kfd, 'kfd')
    k = check_positive(stiffness, 'stiffness')
    d = check_positive(damping, 'damping', allow_zero=True)
    period = check_positive(period, 'period')
    delay = check_delay(delay_steps)

    def fn(g: float) -> float:
        return _rho(w, g * kfp, kfd, k, d, period, delay, delay_state)

    if fn(1.0) < 1.0:
        return _first_crossing(fn, 1.0, factor_hi)
    # unstable: largest g < 1 that is stable (search downward for the first stable factor)
    grid = np.geomspace(1.0, 1e-6, 300)
    prev = grid[0]
    for g in grid[1:]:
        if fn(g) < 1.0:
            a, b = math.log(g), math.log(prev)  # fn(a) stable, fn(b) unstable
            for _ in range(80):
                m = 0.5 * (a + b)
                if fn(math.exp(m)) < 1.0:
                    a = m
                else:
                    b = m
            return math.exp(a)
        prev = g
    return 0.0
