"""The sampled-data force-axis model: continuous poles, exact ZOH discretisation, closed-loop matrix.

Along the wall normal y (thesis 4.16, 4.45), with x = [δ, ẏ] and the wall k δ + d δ̇ acting
continuously while the controller holds v_k for one period T (docs/stability.md):

    ẋ = A x + B v_k,   A = [[0, 1], [-w k, -w d]],   B = [0, 1]^T,
    v_k = w K_fp F_d + w (1 - K_fp) F_used,k - K_fd ẏ_k.

With a force integral z (the extended law ``hybrid_robust``, :func:`force_axis_integral_matrix`):
v_k gains + w K_fp K_fi z_k, z_{k+1} = z_k + T (F_d - F_used,k).

Also: the validation helpers every stability module uses, the matrix exponential (numpy only),
settling times and the free-space approach speed. Pure numpy: the follower's gain schedule
(:mod:`hybrid_follower.gain_schedule`) and the stability tool (:mod:`hybrid_analysis.stability`, which
re-exports this module as ``hybrid_analysis.stability.model``) share it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

THESIS_KFP = 10.0
"""K_fp on the wall normal y, thesis Table A.3."""

THESIS_KFD = 40.0
"""K_fd on the wall normal y [1/s], thesis Table A.3."""

DEFAULT_PERIOD = 0.01
"""Control period T [s] of every scenario (``control_period_s`` of config/scenarios/_common.yaml)."""

SETTLING_BAND = 0.02
"""Settling times here are to 2 % of the initial amplitude of the slowest mode."""

MAX_DELAY_STEPS = 50
"""Largest force-measurement delay (control periods) the delayed model accepts."""


def check_positive(value: float, name: str, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``allow_zero``); ValueError naming ``name`` otherwise."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name}: expected a number, got {value!r}') from None
    if not math.isfinite(out):
        raise ValueError(f'{name}: expected a finite number, got {value!r}')
    if out < 0 or (out == 0 and not allow_zero):
        raise ValueError(f'{name}: expected a {"non-negative" if allow_zero else "positive"} number, got {value!r}')
    return out


def check_delay(value: int) -> int:
    """``delay_steps`` as an int in 0..:data:`MAX_DELAY_STEPS`; ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f'delay_steps: expected an integer >= 0, got {value!r}')
    if value > MAX_DELAY_STEPS:
        raise ValueError(f'delay_steps: {value} is implausibly large (at most {MAX_DELAY_STEPS} supported)')
    return int(value)


def expm(matrix: np.ndarray) -> np.ndarray:
    """e^A by scaling and squaring with a degree-8 diagonal Padé approximant (small dense A).

    Accurate to ~1e-14 relative for the 2x2 / 3x3 matrices used here (checked against the
    closed-form exponential in test/test_stability.py).
    """
    a = np.asarray(matrix, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f'expm: expected a square matrix, got shape {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError('expm: matrix has non-finite entries')
    n = a.shape[0]
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if n else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    a = a / (2.0**squarings)
    q = 8
    c = 1.0
    num = np.eye(n)
    den = np.eye(n)
    power = np.eye(n)
    for j in range(1, q + 1):
        c *= (q - j + 1) / (j * (2 * q - j + 1))
        power = power @ a
        num = num + c * power
        den = den + ((-1) ** j) * c * power
    out = np.linalg.solve(den, num)
    for _ in range(squarings):
        out = out @ out
    return out


def force_axis_continuous_poles(w: float, kfp: float, kfd: float, stiffness: float, damping: float = 0.0) -> np.ndarray:
    """Roots of s² + (K_fd + w K_fp d) s + w K_fp k = 0 (continuous force axis in contact).

    With k = 0 (free space) the roots are 0 and -K_fd: ẏ converges, y is an integrator.
    Returned sorted by decreasing real part (the dominant pole first).
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    kfp = check_positive(kfp, 'kfp')
    kfd = check_positive(kfd, 'kfd')
    k = check_positive(stiffness, 'stiffness', allow_zero=True)
    d = check_positive(damping, 'damping', allow_zero=True)
    roots = np.roots([1.0, kfd + w * kfp * d, w * kfp * k]).astype(complex)
    return roots[np.argsort(-roots.real, kind='stable')]


def plant_discretisation(w: float, stiffness: float, damping: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation (Φ, Γ) of ẋ = A x + B v, x = [δ, ẏ], A = [[0,1],[-wk,-wd]], B = [0,1]^T.

    This is the force axis between two samples: the held input v contains the commanded
    acceleration and the held feed-forward w F_k; the wall force -w (k δ + d ẏ) acts continuously.
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    k = check_positive(stiffness, 'stiffness', allow_zero=True)
    d = check_positive(damping, 'damping', allow_zero=True)
    period = check_positive(period, 'period')
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0] = -w * k
    aug[1, 1] = -w * d
    aug[1, 2] = 1.0
    e = expm(aug * period)
    return e[:2, :2].copy(), e[:2, 2].copy()


def force_axis_discrete_matrix(
    w: float,
    kfp: float,
    kfd: float,
    stiffness: float,
    damping: float = 0.0,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    delay_state: bool = False,
    plant: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Closed-loop matrix of the sampled force axis on z_k = [x_k, x_{k-1}, ..., x_{k-D}], x = [δ, ẏ].

    x_{k+1} = Φ x_k + Γ v_k with v_k = w (1 - K_fp) (k δ + d ẏ)_{k-D} - K_fd ẏ_{k-D'} (+ the constant
    w K_fp F_d, which only sets the equilibrium F = F_d), D' = D if ``delay_state`` else 0.
    ``plant`` may pass a precomputed (Φ, Γ) from :func:`plant_discretisation` (speed).
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    kfp = check_positive(kfp, 'kfp')
    kfd = check_positive(kfd, 'kfd')
    k = check_positive(stiffness, 'stiffness', allow_zero=True)
    d = check_positive(damping, 'damping', allow_zero=True)
    delay = check_delay(delay_steps)
    phi, gamma = plant if plant is not None else plant_discretisation(w, k, d, period)
    n = 2 * (delay + 1)
    a = np.zeros((n, n))
    a[:2, :2] = phi
    force_row = w * (1.0 - kfp) * np.array([k, d])  # acts on x_{k-D}
    damp_row = -kfd * np.array([0.0, 1.0])  # acts on x_k or x_{k-D}
    a[:2, 2 * delay : 2 * delay + 2] += np.outer(gamma, force_row)
    j = 2 * delay if delay_state else 0
    a[:2, j : j + 2] += np.outer(gamma, damp_row)
    for i in range(delay):  # shift register x_{k-i} -> slot i + 1
        a[2 * (i + 1) : 2 * (i + 2), 2 * i : 2 * i + 2] = np.eye(2)
    return a


def force_axis_integral_matrix(
    w: float,
    kfp: float,
    kfd: float,
    kfi: float,
    stiffness: float,
    damping: float = 0.0,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    plant: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Closed-loop matrix of the sampled force axis with a force integral, on [x_k, ..., x_{k-D}, z_k].

    The law of ``hybrid_robust`` on the normal (its equation R.4): v_k = w K_fp (F_d - F_used,k + K_fi z_k)
    + w F_used,k - K_fd ẏ_k, z_{k+1} = z_k + T (F_d - F_used,k), F_used,k = k δ_{k-D} + d ẏ_{k-D} (the
    force D periods old, ẏ current). K_fi = 0 gives :func:`force_axis_discrete_matrix` plus a decoupled
    eigenvalue 1 of z (the integrator integrates nothing but is not driven either), so the integral's
    loop needs K_fi > 0 to be asymptotically stable; ``plant`` as in :func:`force_axis_discrete_matrix`.
    """
    kfi = check_positive(kfi, 'kfi', allow_zero=True)
    delay = check_delay(delay_steps)
    phi, gamma = plant if plant is not None else plant_discretisation(w, stiffness, damping, period)
    a0 = force_axis_discrete_matrix(w, kfp, kfd, stiffness, damping, period, delay, False, (phi, gamma))
    n = a0.shape[0]
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = a0
    a[:2, n] = gamma * (w * kfp * kfi)  # the integral's acceleration w K_fp K_fi z_k
    a[n, n] = 1.0
    a[n, 2 * delay : 2 * delay + 2] = -period * np.array([stiffness, damping])  # z += T (F_d - F_used)
    return a


def spectral_radius(matrix: np.ndarray) -> float:
    """max |λ_i| (the sampled loop is asymptotically stable iff this is < 1)."""
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.size == 0:
        raise ValueError(f'spectral_radius: expected a non-empty square matrix, got shape {m.shape}')
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def force_axis_discrete_poles(
    w: float,
    kfp: float,
    kfd: float,
    stiffness: float,
    damping: float = 0.0,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    delay_state: bool = False,
) -> np.ndarray:
    """Eigenvalues of :func:`force_axis_discrete_matrix`, sorted by decreasing modulus.

    The structural zeros of the delay line (z = 0) are included.
    """
    ev = np.linalg.eigvals(
        force_axis_discrete_matrix(w, kfp, kfd, stiffness, damping, period, delay_steps, delay_state)
    )
    return ev[np.argsort(-np.abs(ev), kind='stable')]


def approach_speed(w: float, kfp: float, kfd: float, force_desired: float) -> float:
    """Terminal free-space speed along the normal, ẏ_∞ = w K_fp F_d / K_fd (F = 0 in 4.45).

    The same value is the fixed point of the sampled loop (ẏ_{k+1} = ẏ_k + T (w K_fp F_d - K_fd ẏ_k)),
    reached if K_fd T < 2.
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    return w * check_positive(kfp, 'kfp') * float(force_desired) / check_positive(kfd, 'kfd')


def settling_time(
    poles: Sequence[complex] | np.ndarray, period: float | None = None, band: float = SETTLING_BAND
) -> float:
    """Time for the slowest mode to decay to ``band`` of its initial amplitude.

    ``period`` None: continuous poles, t_s = ln(1/band) / min(-Re s). Otherwise discrete poles
    (structural zeros ignored), t_s = T ln(1/band) / (-ln max|z|). Infinite if not stable.
    """
    p = np.asarray(poles, dtype=complex)
    if p.size == 0:
        raise ValueError('settling_time: no poles given')
    if not 0 < band < 1:
        raise ValueError(f'settling_time: band must be in (0, 1), got {band}')
    if period is None:
        sigma = -float(np.max(p.real))
        return math.inf if sigma <= 0 else math.log(1.0 / band) / sigma
    period = check_positive(period, 'period')
    r = float(np.max(np.abs(p)))
    return math.inf if r >= 1.0 else math.log(1.0 / band) * period / -math.log(r)
