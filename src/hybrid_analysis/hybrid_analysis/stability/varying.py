"""Slowly varying mobility w(q(t)): frozen-parameter Lyapunov bounds on the rate of change of w."""

from __future__ import annotations

import math

import numpy as np

from hybrid_analysis.stability.model import (
    DEFAULT_PERIOD,
    check_delay,
    check_positive,
    force_axis_discrete_matrix,
    spectral_radius,
)


def lyapunov_continuous(a: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """P = P^T > 0 with A^T P + P A = -Q (Q = I by default); A must be Hurwitz."""
    a = np.asarray(a, dtype=float)
    n = a.shape[0]
    q = np.eye(n) if q is None else np.asarray(q, dtype=float)
    if np.max(np.linalg.eigvals(a).real) >= 0:
        raise ValueError('lyapunov_continuous: A is not Hurwitz (the frozen loop is not stable)')
    eye = np.eye(n)
    p = np.linalg.solve(np.kron(eye, a.T) + np.kron(a.T, eye), -q.reshape(-1, order='F')).reshape((n, n), order='F')
    return 0.5 * (p + p.T)


def lyapunov_discrete(a: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """P = P^T > 0 with A^T P A - P = -Q (Q = I by default); A must be Schur (spectral radius < 1)."""
    a = np.asarray(a, dtype=float)
    n = a.shape[0]
    q = np.eye(n) if q is None else np.asarray(q, dtype=float)
    if spectral_radius(a) >= 1.0:
        raise ValueError('lyapunov_discrete: A is not Schur (the frozen sampled loop is not stable)')
    p = np.linalg.solve(np.eye(n * n) - np.kron(a.T, a.T), q.reshape(-1, order='F')).reshape((n, n), order='F')
    return 0.5 * (p + p.T)


def relative_rate_bound(
    w_min: float, w_max: float, kfp: float, kfd: float, stiffness: float, damping: float = 0.0, grid: int = 4000
) -> float:
    """Largest μ such that ẇ/w <= μ keeps the *continuous* force loop exponentially stable, for any
    w(t) in [w_min, w_max] [1/s].

    In contact, e = δ - F_d/k obeys ë + c ė + a k e = 0 with a = w K_fp, c = K_fd + a d. With
    V = ½ ė² + ½ a k e² + ε e ė (positive for ε² < a k),
    V̇ = -(c - ε) ė² - k (ε a - ½ ȧ) e² - ε c e ė, negative definite iff
    k a (c - ε)(ε - μ/2) > ε² c² / 4 with μ = ȧ/a. Hence μ_max = max_ε min_a [2ε - ε² c² / (2 k a (c - ε))].
    Only *increases* of w are restricted (ȧ < 0 helps).
    """
    w_min, w_max = check_positive(w_min, 'w_min'), check_positive(w_max, 'w_max')
    if w_max < w_min:
        raise ValueError(f'relative_rate_bound: w_max ({w_max}) < w_min ({w_min})')
    k = check_positive(stiffness, 'stiffness')
    d = check_positive(damping, 'damping', allow_zero=True)
    a = np.linspace(w_min, w_max, 21) * check_positive(kfp, 'kfp')
    c = check_positive(kfd, 'kfd') + a * d
    eps_hi = 0.999 * min(float(c.min()), float(np.sqrt(a * k).min()))
    eps = np.linspace(eps_hi / grid, eps_hi, grid)[:, None]
    values = np.min(2 * eps - eps**2 * c**2 / (2 * k * a * (c - eps)), axis=1)
    return float(max(0.0, values.max()))


def sampled_rate_bound(
    w_min: float,
    w_max: float,
    kfp: float,
    kfd: float,
    stiffness: float,
    damping: float = 0.0,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    samples: int = 21,
) -> float:
    """Largest change of w per control period that keeps the *sampled* loop exponentially stable,
    for any w_k in [w_min, w_max] (0.0 if a frozen loop in the range is unstable).

    With the energy scaling S = diag(√(w̄ K_fp k), 1, ...) (w̄ the mid value), A_s(w) = S A_d(w) S^-1
    and P(w) from A_s^T P A_s - P = -I, V_k = z_k^T S^T P(w_k) S z_k obeys
    V_{k+1} - V_k <= -(1 - ||A_s||² ||P(w_{k+1}) - P(w_k)||) |S z_k|², so |Δw| < 1 / (max ||A_s||² max ||P'||)
    suffices. Sufficient, not necessary (conservative).
    """
    w_min, w_max = check_positive(w_min, 'w_min'), check_positive(w_max, 'w_max')
    if w_max < w_min:
        raise ValueError(f'sampled_rate_bound: w_max ({w_max}) < w_min ({w_min})')
    k = check_positive(stiffness, 'stiffness')
    delay = check_delay(delay_steps)
    w_mid = 0.5 * (w_min + w_max)
    scale = np.diag(np.tile([math.sqrt(w_mid * kfp * k), 1.0], delay + 1))
    inv = np.linalg.inv(scale)
    h = max(1e-8, 1e-5 * w_min)
    dp, an = 0.0, 0.0
    for w in np.linspace(w_min, w_max, samples):
        mats = [
            scale @ force_axis_discrete_matrix(x, kfp, kfd, k, damping, period, delay) @ inv for x in (w - h, w, w + h)
        ]
        if max(spectral_radius(m) for m in mats) >= 1.0:
            return 0.0
        p_lo, p_hi = lyapunov_discrete(mats[0]), lyapunov_discrete(mats[2])
        dp = max(dp, float(np.linalg.norm((p_hi - p_lo) / (2 * h), 2)))
        an = max(an, float(np.linalg.norm(mats[1], 2)))
    return math.inf if dp == 0 else 1.0 / (an * an * dp)
