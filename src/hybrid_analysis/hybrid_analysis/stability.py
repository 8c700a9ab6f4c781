"""Stability of the hybrid controller's force axis: continuous, sampled-data (ZOH) and delayed.

The thesis proves the position loop (4.42-4.44) and leaves the force loop open (4.45). Along the
wall normal y, with the exact model, the measured force F fed forward through J^T F (4.29) and
S_f selecting y only, the task-space dynamics are (4.16, 4.45)

    ÿ = u_y + w (F_used - F(t)),    u_y = w K_fp (F_d - F_used) - K_fd ẏ,    w = e_y^T W e_y,

where W = J_a M^-1 J^T (4.17) and only W's column y matters because F acts along y only.
In continuous time (F_used = F(t)) and on a Kelvin-Voigt wall F = k δ + d δ̇ (δ = penetration)
this is the linear second-order loop

    s² + (K_fd + w K_fp d) s + w K_fp k = 0.                                 (continuous poles)

The controller, however, samples every T seconds and holds its torque (zero-order hold): the
commanded acceleration u_k *and* the feed-forward w F_k are held while the contact force F(t)
keeps acting continuously. Between samples the plant is therefore the LTI system

    ẋ = A x + B v_k,   x = [δ, ẏ],   A = [[0, 1], [-w k, -w d]],   B = [0, 1]^T,
    v_k = w K_fp F_d + w (1 - K_fp) F_used,k - K_fd ẏ_k,   F_used,k = k δ_{k-D} + d ẏ_{k-D},

which is discretised exactly (Φ = e^{AT}, Γ = ∫_0^T e^{As} ds B, matrix exponential by Padé
scaling-and-squaring, numpy only). D = ``delay_steps`` models a force measurement that is D
control periods old (the state ẏ is current unless ``delay_state=True``). The closed-loop
discrete matrix acts on z_k = [x_k, x_{k-1}, ..., x_{k-D}] (2 (D + 1) states); the loop is
stable iff its spectral radius is < 1.

The repulsive field of the thesis is linearised at the distance ρ* where it gives the operating
force: k_loc = -dF/dρ(ρ*) = η (3/ρ*⁴ - 2/(ρ0 ρ*³)), d = 0. That is a *local* result: the field
stiffens like 1/ρ⁴ toward the wall, so a transient that dips closer sees a larger stiffness
(see docs/stability.md). :func:`simulate_force_axis` integrates the nonlinear, unilateral,
sampled 1-D loop for such questions (impact peak, bouncing).

CLI: ``python -m hybrid_analysis.stability --help`` (console script ``stability``).
Pure numpy; the model is only needed for :func:`mobility_along_normal` and ``--scenario``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from arm_sim.contact import repulsive_distance_for_force, repulsive_force, repulsive_stiffness

THESIS_KFP = 10.0  # Table A.3, K_fp on y
THESIS_KFD = 40.0  # Table A.3, K_fd on y
DEFAULT_PERIOD = 0.01
DEFAULT_STIFFNESS = 1e4
DEFAULT_DAMPING = 50.0
DEFAULT_ETA = 2e-3  # = wall.repulsive.eta of config/scenarios/_common.yaml (checked by test_stability.py)
DEFAULT_RHO0 = 0.05
DEFAULT_RHO_MIN = 1e-3
DEFAULT_FORCE = 10.0
SETTLING_BAND = 0.02  # 2 % settling time


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------
def _positive(value: float, name: str, allow_zero: bool = False) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name}: expected a number, got {value!r}') from None
    if not math.isfinite(out):
        raise ValueError(f'{name}: expected a finite number, got {value!r}')
    if out < 0 or (out == 0 and not allow_zero):
        raise ValueError(f'{name}: expected a {"non-negative" if allow_zero else "positive"} number, got {value!r}')
    return out


def _delay(value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f'delay_steps: expected an integer >= 0, got {value!r}')
    if value > 50:
        raise ValueError(f'delay_steps: {value} is implausibly large (at most 50 supported)')
    return int(value)


# --------------------------------------------------------------------------------------------
# matrix exponential (numpy only: scipy is not a dependency of this project)
# --------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------
# the force-axis models
# --------------------------------------------------------------------------------------------
def force_axis_continuous_poles(w: float, kfp: float, kfd: float, stiffness: float,
                                damping: float = 0.0) -> np.ndarray:
    """Roots of s² + (K_fd + w K_fp d) s + w K_fp k = 0 (continuous force axis in contact).

    With k = 0 (free space) the roots are 0 and -K_fd: ẏ converges, y is an integrator.
    Returned sorted by decreasing real part (the dominant pole first).
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    kfp = _positive(kfp, 'kfp')
    kfd = _positive(kfd, 'kfd')
    k = _positive(stiffness, 'stiffness', allow_zero=True)
    d = _positive(damping, 'damping', allow_zero=True)
    roots = np.roots([1.0, kfd + w * kfp * d, w * kfp * k]).astype(complex)
    return roots[np.argsort(-roots.real, kind='stable')]


def plant_discretisation(w: float, stiffness: float, damping: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation (Φ, Γ) of ẋ = A x + B v, x = [δ, ẏ], A = [[0,1],[-wk,-wd]], B = [0,1]^T.

    This is the force axis between two samples: the held input v contains the commanded
    acceleration and the held feed-forward w F_k; the wall force -w (k δ + d ẏ) acts continuously.
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    k = _positive(stiffness, 'stiffness', allow_zero=True)
    d = _positive(damping, 'damping', allow_zero=True)
    period = _positive(period, 'period')
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0] = -w * k
    aug[1, 1] = -w * d
    aug[1, 2] = 1.0
    e = expm(aug * period)
    return e[:2, :2].copy(), e[:2, 2].copy()


def force_axis_discrete_matrix(w: float, kfp: float, kfd: float, stiffness: float, damping: float = 0.0,
                               period: float = DEFAULT_PERIOD, delay_steps: int = 0,
                               delay_state: bool = False,
                               plant: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Closed-loop matrix of the sampled force axis on z_k = [x_k, x_{k-1}, ..., x_{k-D}], x = [δ, ẏ].

    x_{k+1} = Φ x_k + Γ v_k with v_k = w (1 - K_fp) (k δ + d ẏ)_{k-D} - K_fd ẏ_{k-D'} (+ the constant
    w K_fp F_d, which only sets the equilibrium F = F_d), D' = D if ``delay_state`` else 0.
    ``plant`` may pass a precomputed (Φ, Γ) from :func:`plant_discretisation` (speed).
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    kfp = _positive(kfp, 'kfp')
    kfd = _positive(kfd, 'kfd')
    k = _positive(stiffness, 'stiffness', allow_zero=True)
    d = _positive(damping, 'damping', allow_zero=True)
    delay = _delay(delay_steps)
    phi, gamma = plant if plant is not None else plant_discretisation(w, k, d, period)
    n = 2 * (delay + 1)
    a = np.zeros((n, n))
    a[:2, :2] = phi
    force_row = w * (1.0 - kfp) * np.array([k, d])  # acts on x_{k-D}
    damp_row = -kfd * np.array([0.0, 1.0])  # acts on x_k or x_{k-D}
    a[:2, 2 * delay:2 * delay + 2] += np.outer(gamma, force_row)
    j = 2 * delay if delay_state else 0
    a[:2, j:j + 2] += np.outer(gamma, damp_row)
    for i in range(delay):  # shift register x_{k-i} -> slot i + 1
        a[2 * (i + 1):2 * (i + 2), 2 * i:2 * i + 2] = np.eye(2)
    return a


def spectral_radius(matrix: np.ndarray) -> float:
    """max |λ_i| (the sampled loop is asymptotically stable iff this is < 1)."""
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.size == 0:
        raise ValueError(f'spectral_radius: expected a non-empty square matrix, got shape {m.shape}')
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def force_axis_discrete_poles(w: float, kfp: float, kfd: float, stiffness: float, damping: float = 0.0,
                              period: float = DEFAULT_PERIOD, delay_steps: int = 0,
                              delay_state: bool = False) -> np.ndarray:
    """Eigenvalues of :func:`force_axis_discrete_matrix`, sorted by decreasing modulus.

    The structural zeros of the delay line (z = 0) are included.
    """
    ev = np.linalg.eigvals(force_axis_discrete_matrix(w, kfp, kfd, stiffness, damping, period, delay_steps,
                                                      delay_state))
    return ev[np.argsort(-np.abs(ev), kind='stable')]


def _rho(w: float, kfp: float, kfd: float, k: float, d: float, period: float, delay: int,
         delay_state: bool) -> float:
    return spectral_radius(force_axis_discrete_matrix(w, kfp, kfd, k, d, period, delay, delay_state))


def _first_crossing(fn: Callable[[float], float], lo: float, hi: float, points: int = 400,
                    iterations: int = 80) -> float | None:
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


def max_stable_stiffness(w: float, kfp: float, kfd: float, damping: float = 0.0,
                         period: float = DEFAULT_PERIOD, delay_steps: int = 0, delay_state: bool = False,
                         k_lo: float = 1e-3, k_hi: float = 1e12) -> float | None:
    """Largest wall stiffness k [N/m] for which the sampled force axis is stable (spectral radius < 1).

    The stable set of k, starting from k -> 0+, is scanned on a log grid and its first boundary is
    refined by bisection, so the result is the edge of the connected stable interval (0, k_max).
    None if no instability is found up to ``k_hi``; 0.0 if the loop is unstable already at ``k_lo``
    (e.g. wall damping fed back with a delay: see docs/stability.md).
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = _positive(kfp, 'kfp'), _positive(kfd, 'kfd')
    d = _positive(damping, 'damping', allow_zero=True)
    period = _positive(period, 'period')
    delay = _delay(delay_steps)
    if not 0 < k_lo < k_hi:
        raise ValueError(f'max_stable_stiffness: expected 0 < k_lo < k_hi, got {k_lo}, {k_hi}')
    kmax = _first_crossing(lambda k: _rho(w, kfp, kfd, k, d, period, delay, delay_state), k_lo, k_hi)
    return 0.0 if kmax == k_lo else kmax


def approximate_max_stiffness(w: float, kfp: float, kfd: float, damping: float = 0.0,
                              period: float = DEFAULT_PERIOD) -> float:
    """Rule of thumb for the delay-free sampled loop: k_max ≈ 2 (K_fd / (w (K_fp - 1)) + d) / T.

    Derivation: the wall's own spring w k and damper w d act continuously (and passively); what is
    sampled is the *net* force feedback w (K_fp - 1)(k δ + d ẏ) (error term minus the held J^T F
    feed-forward) plus K_fd ẏ. For √(wk) T small this is a double integrator under a ZOH PD with
    k_p = w (K_fp - 1) k, k_d = K_fd + w (K_fp - 1) d, whose Jury condition k_p T / 2 < k_d gives the
    formula. Infinite for K_fp <= 1 (no net sampled stiffness feedback). Within ~10 % of
    :func:`max_stable_stiffness` for the thesis's gains (test_stability.py).
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = _positive(kfp, 'kfp'), _positive(kfd, 'kfd')
    d = _positive(damping, 'damping', allow_zero=True)
    period = _positive(period, 'period')
    if kfp <= 1.0:
        return math.inf
    return 2.0 * (kfd / (w * (kfp - 1.0)) + d) / period


def max_stable_force(w: float, kfp: float, kfd: float, eta: float, rho0: float = DEFAULT_RHO0,
                     rho_min: float = DEFAULT_RHO_MIN, period: float = DEFAULT_PERIOD, delay_steps: int = 0,
                     delay_state: bool = False, f_hi: float = 1e4) -> float | None:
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


def gain_margin(w: float, kfp: float, kfd: float, stiffness: float, damping: float = 0.0,
                period: float = DEFAULT_PERIOD, delay_steps: int = 0, delay_state: bool = False,
                factor_hi: float = 1e6) -> float | None:
    """Factor g by which K_fp can be multiplied before the sampled force axis becomes unstable.

    g < 1 means the given point is already unstable (then g is the factor to *reduce* K_fp by to
    regain stability, searched downward). None if no boundary is found below ``factor_hi``.
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = _positive(kfp, 'kfp'), _positive(kfd, 'kfd')
    k = _positive(stiffness, 'stiffness')
    d = _positive(damping, 'damping', allow_zero=True)
    period = _positive(period, 'period')
    delay = _delay(delay_steps)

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


def approach_speed(w: float, kfp: float, kfd: float, force_desired: float) -> float:
    """Terminal free-space speed along the normal, ẏ_∞ = w K_fp F_d / K_fd (F = 0 in 4.45).

    The same value is the fixed point of the sampled loop (ẏ_{k+1} = ẏ_k + T (w K_fp F_d - K_fd ẏ_k)),
    reached if K_fd T < 2.
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    return w * _positive(kfp, 'kfp') * float(force_desired) / _positive(kfd, 'kfd')


def settling_time(poles: Sequence[complex], period: float | None = None, band: float = SETTLING_BAND) -> float:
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
    period = _positive(period, 'period')
    r = float(np.max(np.abs(p)))
    return math.inf if r >= 1.0 else math.log(1.0 / band) * period / -math.log(r)


def repulsive_linearisation(force: float, eta: float, rho0: float = DEFAULT_RHO0,
                            rho_min: float = DEFAULT_RHO_MIN) -> tuple[float, float]:
    """(ρ*, k_loc): the distance where the repulsive field gives ``force`` and its local stiffness -dF/dρ."""
    force = _positive(force, 'force')
    eta = _positive(eta, 'eta')
    rho0 = _positive(rho0, 'rho0')
    rho_min = _positive(rho_min, 'rho_min')
    if rho_min >= rho0:
        raise ValueError(f'rho_min: expected < rho0 = {rho0}, got {rho_min}')
    rho = repulsive_distance_for_force(force, eta, rho0)
    if rho < rho_min:  # the tangent continuation: F linear in ρ below rho_min
        slope = repulsive_stiffness(rho_min, eta, rho0, rho_min)
        f_min = repulsive_force(rho_min, eta, rho0, rho_min)
        return rho_min - (force - f_min) / slope, slope
    return rho, repulsive_stiffness(rho, eta, rho0, rho_min)


def mobility_along_normal(model: Any, q: np.ndarray, axis: int | Sequence[float] = 1) -> float:
    """w = n^T W n with W = J_a M^-1 J^T (4.17) at configuration q.

    ``axis`` is a task-axis index (0..5; 1 = y, the thesis's wall normal) or a unit 3-vector for a
    general wall normal (then w = n^T J_v M^-1 J_v^T n, J_v the linear rows). ``model`` is an
    :class:`arm_sim.model.ArmModel`.
    """
    from arm_sim.task_space import mobility_tensor, task_state

    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f'q: expected 6 finite joint angles, got {q}')
    data = model.new_data()
    zero = np.zeros(6)
    terms = model.terms(data, q, zero)
    if isinstance(axis, (int, np.integer)) and not isinstance(axis, bool):
        if not 0 <= axis < 6:
            raise ValueError(f'axis: expected a task-axis index 0..5, got {axis}')
        st = task_state(terms, zero)
        w_mat = mobility_tensor(st.analytical_jacobian, terms.mass_matrix, terms.jacobian)
        return float(w_mat[axis, axis])
    n = np.asarray(axis, dtype=float)
    if n.shape != (3,) or not np.isclose(np.linalg.norm(n), 1.0):
        raise ValueError(f'axis: expected a task-axis index or a unit 3-vector, got {axis!r}')
    jv = terms.jacobian[:3]
    return float(n @ jv @ np.linalg.solve(terms.mass_matrix, jv.T) @ n)


# --------------------------------------------------------------------------------------------
# nonlinear 1-D sampled loop (unilateral contact, repulsive field), for impacts and bouncing
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ContactSpec:
    """The wall along the normal: ``spring_damper`` (k, d) or ``repulsive`` (η, ρ0, ρ_min)."""

    model: str = 'spring_damper'
    stiffness: float = DEFAULT_STIFFNESS
    damping: float = DEFAULT_DAMPING
    eta: float = DEFAULT_ETA
    rho0: float = DEFAULT_RHO0
    rho_min: float = DEFAULT_RHO_MIN

    def __post_init__(self) -> None:
        if self.model not in ('spring_damper', 'repulsive'):
            raise ValueError(f"contact: expected 'spring_damper' or 'repulsive', got {self.model!r}")
        _positive(self.stiffness, 'stiffness')
        _positive(self.damping, 'damping', allow_zero=True)
        _positive(self.eta, 'eta')
        _positive(self.rho0, 'rho0')
        if not 0 < self.rho_min < self.rho0:
            raise ValueError(f'rho_min: expected 0 < rho_min < rho0 = {self.rho0}, got {self.rho_min}')

    def force(self, delta: float, delta_dot: float) -> float:
        """F on penetration δ (> 0 inside the wall), as arm_sim.contact.Wall.normal_force."""
        if self.model == 'repulsive':
            return repulsive_force(-delta, self.eta, self.rho0, self.rho_min)
        if delta <= 0.0:
            return 0.0
        return max(0.0, self.stiffness * delta + self.damping * delta_dot)

    def linearise(self, force: float) -> tuple[float, float, float]:
        """(k, d, δ*) of the linearised wall at the operating force."""
        if self.model == 'repulsive':
            rho, k = repulsive_linearisation(force, self.eta, self.rho0, self.rho_min)
            return k, 0.0, -rho
        return self.stiffness, self.damping, force / self.stiffness


def simulate_force_axis(w: float, kfp: float, kfd: float, contact: ContactSpec,
                        force_desired: Callable[[float], float] | float, duration: float,
                        delta0: float, velocity0: float = 0.0, period: float = DEFAULT_PERIOD,
                        delay_steps: int = 0, substeps: int = 20) -> dict[str, np.ndarray]:
    """The reduced 1-D sampled-data loop with the real (unilateral / nonlinear) wall.

    ÿ = v_k - w F(δ, ẏ) between samples (RK4, ``substeps`` per period), v_k as in the module
    docstring with F sampled at t_k (D periods old). Returns per-sample arrays t, delta, velocity,
    force (the measured force at each sample).
    """
    w = _positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = _positive(kfp, 'kfp'), _positive(kfd, 'kfd')
    duration, period = _positive(duration, 'duration'), _positive(period, 'period')
    delay = _delay(delay_steps)
    if substeps < 1:
        raise ValueError(f'substeps: expected >= 1, got {substeps}')
    fd = force_desired if callable(force_desired) else (lambda _t, v=float(force_desired): v)
    n = int(round(duration / period))
    h = period / substeps
    t_out, d_out, v_out, f_out = (np.empty(n) for _ in range(4))
    delta, vel = float(delta0), float(velocity0)
    history = [contact.force(delta, vel)] * (delay + 1)
    for k in range(n):
        t = k * period
        f_meas = contact.force(delta, vel)
        history = [*history[1:], f_meas]
        f_used = history[0]
        v_cmd = w * kfp * (fd(t) - f_used) - kfd * vel + w * f_used
        t_out[k], d_out[k], v_out[k], f_out[k] = t, delta, vel, f_meas

        def acc(dl: float, vl: float, v_cmd: float = v_cmd) -> float:
            return v_cmd - w * contact.force(dl, vl)

        for _ in range(substeps):
            a1 = acc(delta, vel)
            a2 = acc(delta + 0.5 * h * vel, vel + 0.5 * h * a1)
            a3 = acc(delta + 0.5 * h * (vel + 0.5 * h * a1), vel + 0.5 * h * a2)
            a4 = acc(delta + h * (vel + 0.5 * h * a2), vel + h * a3)
            delta, vel = (delta + h * vel + h * h / 6.0 * (a1 + a2 + a3),
                          vel + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4))
        if not (math.isfinite(delta) and math.isfinite(vel)):
            raise ArithmeticError('simulate_force_axis: state became non-finite')
    return {'t': t_out, 'delta': d_out, 'velocity': v_out, 'force': f_out}


def impact_first_sample_force(w: float, contact_speed: float, stiffness: float, damping: float,
                              period: float = DEFAULT_PERIOD, points: int = 200) -> float:
    """Largest spring_damper force during the first control period after touching the wall.

    Until the next sample the controller still holds the free-space command (at terminal speed
    u = 0, feed-forward F = 0), so the arm meets the wall with its *physical* inertia 1/w:
    F(τ) = [k, d] e^{Aτ} [0, v0], τ in [0, T]. For small √(wk) T this is ≈ v0 (d + k T), the
    worst case over the contact phase; later samples react through K_fp (see docs/stability.md).
    """
    v0 = _positive(contact_speed, 'contact_speed')
    taus = np.linspace(period / points, period, points)
    row, x0 = np.array([stiffness, damping]), np.array([0.0, v0])
    return float(max(damping * v0, *(row @ plant_discretisation(w, stiffness, damping, tau)[0] @ x0 for tau in taus)))


def impact_peak_force(w: float, kfp: float, kfd: float, contact: ContactSpec, force_desired: float,
                      period: float = DEFAULT_PERIOD, delay_steps: int = 0, phases: int = 10,
                      duration: float = 1.0) -> tuple[float, float]:
    """(min, max) over the contact phase of the peak force when the reduced sampled loop arrives at
    terminal free-space speed (:func:`approach_speed`) and hits the wall.

    The phase (where in the control period the contact begins) is varied over ``phases`` values.
    """
    v0 = approach_speed(w, kfp, kfd, force_desired)
    if v0 <= 0:
        raise ValueError('impact_peak_force: F_d must be > 0 for the arm to approach the wall')
    start = -(contact.rho0 if contact.model == 'repulsive' else 0.0) - 0.02
    peaks = []
    for phase in np.arange(phases) / phases:
        r = simulate_force_axis(w, kfp, kfd, contact, force_desired, duration, start - phase * v0 * period, v0,
                                period, delay_steps)
        peaks.append(float(r['force'].max()))
    return min(peaks), max(peaks)


# --------------------------------------------------------------------------------------------
# slowly varying mobility w(q(t)): frozen-parameter Lyapunov bounds
# --------------------------------------------------------------------------------------------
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


def relative_rate_bound(w_min: float, w_max: float, kfp: float, kfd: float, stiffness: float,
                        damping: float = 0.0, grid: int = 4000) -> float:
    """Largest μ such that ẇ/w <= μ keeps the *continuous* force loop exponentially stable, for any
    w(t) in [w_min, w_max] [1/s].

    In contact, e = δ - F_d/k obeys ë + c ė + a k e = 0 with a = w K_fp, c = K_fd + a d. With
    V = ½ ė² + ½ a k e² + ε e ė (positive for ε² < a k),
    V̇ = -(c - ε) ė² - k (ε a - ½ ȧ) e² - ε c e ė, negative definite iff
    k a (c - ε)(ε - μ/2) > ε² c² / 4 with μ = ȧ/a. Hence μ_max = max_ε min_a [2ε - ε² c² / (2 k a (c - ε))].
    Only *increases* of w are restricted (ȧ < 0 helps).
    """
    w_min, w_max = _positive(w_min, 'w_min'), _positive(w_max, 'w_max')
    if w_max < w_min:
        raise ValueError(f'relative_rate_bound: w_max ({w_max}) < w_min ({w_min})')
    k = _positive(stiffness, 'stiffness')
    d = _positive(damping, 'damping', allow_zero=True)
    a = np.linspace(w_min, w_max, 21) * _positive(kfp, 'kfp')
    c = _positive(kfd, 'kfd') + a * d
    eps_hi = 0.999 * min(float(c.min()), float(np.sqrt(a * k).min()))
    eps = np.linspace(eps_hi / grid, eps_hi, grid)[:, None]
    values = np.min(2 * eps - eps**2 * c**2 / (2 * k * a * (c - eps)), axis=1)
    return float(max(0.0, values.max()))


def sampled_rate_bound(w_min: float, w_max: float, kfp: float, kfd: float, stiffness: float,
                       damping: float = 0.0, period: float = DEFAULT_PERIOD, delay_steps: int = 0,
                       samples: int = 21) -> float:
    """Largest change of w per control period that keeps the *sampled* loop exponentially stable,
    for any w_k in [w_min, w_max] (0.0 if a frozen loop in the range is unstable).

    With the energy scaling S = diag(√(w̄ K_fp k), 1, ...) (w̄ the mid value), A_s(w) = S A_d(w) S^-1
    and P(w) from A_s^T P A_s - P = -I, V_k = z_k^T S^T P(w_k) S z_k obeys
    V_{k+1} - V_k <= -(1 - ||A_s||² ||P(w_{k+1}) - P(w_k)||) |S z_k|², so |Δw| < 1 / (max ||A_s||² max ||P'||)
    suffices. Sufficient, not necessary (conservative).
    """
    w_min, w_max = _positive(w_min, 'w_min'), _positive(w_max, 'w_max')
    if w_max < w_min:
        raise ValueError(f'sampled_rate_bound: w_max ({w_max}) < w_min ({w_min})')
    k = _positive(stiffness, 'stiffness')
    delay = _delay(delay_steps)
    w_mid = 0.5 * (w_min + w_max)
    scale = np.diag(np.tile([math.sqrt(w_mid * kfp * k), 1.0], delay + 1))
    inv = np.linalg.inv(scale)
    h = max(1e-8, 1e-5 * w_min)
    dp, an = 0.0, 0.0
    for w in np.linspace(w_min, w_max, samples):
        mats = [scale @ force_axis_discrete_matrix(x, kfp, kfd, k, damping, period, delay) @ inv
                for x in (w - h, w, w + h)]
        if max(spectral_radius(m) for m in mats) >= 1.0:
            return 0.0
        p_lo, p_hi = lyapunov_discrete(mats[0]), lyapunov_discrete(mats[2])
        dp = max(dp, float(np.linalg.norm((p_hi - p_lo) / (2 * h), 2)))
        an = max(an, float(np.linalg.norm(mats[1], 2)))
    return math.inf if dp == 0 else 1.0 / (an * an * dp)


# --------------------------------------------------------------------------------------------
# the whole analysis of one operating point
# --------------------------------------------------------------------------------------------
@dataclass
class ForceAxisReport:
    w: float
    w_source: str
    kfp: float
    kfd: float
    contact: str
    stiffness: float  # k (local stiffness for repulsive)
    damping: float
    operating_force: float
    operating_penetration: float  # δ* (negative: distance in front of the wall, repulsive)
    period: float
    delay_steps: int
    delay_state: bool
    continuous_poles: list[complex]
    continuous_settling_time: float
    discrete_poles: list[complex]
    spectral_radius: float
    stable: bool
    discrete_settling_time: float
    equivalent_continuous_poles: list[complex]  # ln(z)/T of the two non-delay poles
    approach_speed: float
    k_max: float | None
    gain_margin: float | None
    k_max_by_delay: dict[int, float | None]
    k_max_rule_of_thumb: float  # 2 (K_fd / (w (K_fp - 1)) + d) / T, delay 0
    max_stable_force: float | None  # repulsive only: largest stable operating force at this w
    impact_first_sample_force: float | None  # spring_damper only: worst first-period force at contact speed
    impact_peak_force_range: tuple[float, float] | None  # reduced sampled loop, over the contact phase

    def to_json(self) -> dict[str, Any]:
        def enc(v: Any) -> Any:
            if isinstance(v, complex):
                return {'re': v.real, 'im': v.imag}
            if isinstance(v, float) and not math.isfinite(v):
                return None if math.isnan(v) else ('inf' if v > 0 else '-inf')
            if isinstance(v, (list, tuple)):
                return [enc(x) for x in v]
            if isinstance(v, dict):
                return {str(k): enc(x) for k, x in v.items()}
            return v
        return {k: enc(v) for k, v in asdict(self).items()}


def analyse_force_axis(w: float, kfp: float = THESIS_KFP, kfd: float = THESIS_KFD,
                       contact: ContactSpec | None = None, operating_force: float = DEFAULT_FORCE,
                       period: float = DEFAULT_PERIOD, delay_steps: int = 0, delay_state: bool = False,
                       w_source: str = 'given') -> ForceAxisReport:
    """Every figure the CLI prints, for one operating point."""
    contact = contact or ContactSpec()
    delay = _delay(delay_steps)
    k, d, delta_star = contact.linearise(_positive(operating_force, 'force'))
    cont = force_axis_continuous_poles(w, kfp, kfd, k, d)
    disc = force_axis_discrete_poles(w, kfp, kfd, k, d, period, delay, delay_state)
    rho = float(np.max(np.abs(disc)))
    # The two "plant" poles: the ones nearest exp(s T) of the continuous poles.
    nonzero = [complex(z) for z in disc if abs(z) > 1e-12]
    equivalent = [complex(np.log(z) / period) for z in nonzero[:2]] if len(nonzero) >= 2 else []
    kmax = {D: max_stable_stiffness(w, kfp, kfd, d, period, D, delay_state) for D in sorted({0, 1, delay})}
    v0 = approach_speed(w, kfp, kfd, operating_force)
    first = impact_first_sample_force(w, v0, k, d, period) if contact.model == 'spring_damper' else None
    try:
        peak: tuple[float, float] | None = impact_peak_force(w, kfp, kfd, contact, operating_force, period, delay)
    except ArithmeticError:  # the reduced loop diverged (far outside the stable region)
        peak = None
    return ForceAxisReport(
        w=float(w), w_source=w_source, kfp=float(kfp), kfd=float(kfd), contact=contact.model, stiffness=float(k),
        damping=float(d), operating_force=float(operating_force), operating_penetration=float(delta_star),
        period=float(period), delay_steps=delay, delay_state=delay_state,
        continuous_poles=[complex(p) for p in cont], continuous_settling_time=settling_time(cont),
        discrete_poles=[complex(z) for z in disc], spectral_radius=rho, stable=rho < 1.0,
        discrete_settling_time=settling_time(disc, period), equivalent_continuous_poles=equivalent,
        approach_speed=v0, k_max=kmax[delay],
        gain_margin=gain_margin(w, kfp, kfd, k, d, period, delay, delay_state), k_max_by_delay=kmax,
        k_max_rule_of_thumb=approximate_max_stiffness(w, kfp, kfd, d, period),
        max_stable_force=(max_stable_force(w, kfp, kfd, contact.eta, contact.rho0, contact.rho_min, period, delay,
                                           delay_state) if contact.model == 'repulsive' else None),
        impact_first_sample_force=first, impact_peak_force_range=peak)


def contact_configuration(scenario: Any, contact: ContactSpec | None = None,
                          operating_force: float = DEFAULT_FORCE) -> tuple[np.ndarray, np.ndarray, int]:
    """(q, pose, axis): IK of the leader's reference pose at t = 0, moved along the wall normal to the
    equilibrium of the linearised wall at the operating force (δ* = F/k, or ρ* in front for repulsive).

    The wall normal must be a world axis (the thesis's y); ``axis`` is its task index.
    """
    from arm_sim.ik import solve_ik
    from arm_sim.model import ArmModel

    normal = np.asarray(scenario.wall.normal, dtype=float)
    axis = int(np.argmax(np.abs(normal)))
    if not np.isclose(abs(normal[axis]), 1.0):
        raise ValueError(f'scenario {scenario.name}: the wall normal {normal.tolist()} is not a world axis')
    contact = contact or ContactSpec()
    _, _, delta_star = contact.linearise(operating_force)
    pose, _, _ = scenario.leader.trajectory.sample(0.0)
    pose = np.array(pose, dtype=float)
    pose[axis] = scenario.wall.offset * normal[axis] + delta_star * normal[axis]
    model = ArmModel(scenario.robot)
    q = solve_ik(model, pose, scenario.leader.initial_guess)
    return q, pose, axis


def scenario_mobility(name: str, contact: ContactSpec | None = None,
                      operating_force: float = DEFAULT_FORCE) -> tuple[float, np.ndarray, np.ndarray]:
    """(w, q, pose) at the contact configuration of a scenario (see :func:`contact_configuration`)."""
    from arm_sim.model import ArmModel
    from hybrid_bringup.scenario import load_scenario

    scenario = load_scenario(name)
    q, pose, axis = contact_configuration(scenario, contact, operating_force)
    return mobility_along_normal(ArmModel(scenario.robot), q, axis), q, pose


def mobility_along_trajectory(name: str, duration: float | None = None, samples: int = 200,
                              contact: ContactSpec | None = None,
                              operating_force: float = DEFAULT_FORCE) -> dict[str, np.ndarray]:
    """w(t) along a scenario's leader reference, each pose moved to the contact equilibrium along
    the normal and solved by IK (warm-started), plus ẇ by central differences.

    ``duration`` defaults to one period of a circle (2π/ω) or 1 s for a constant reference.
    """
    from arm_sim.ik import solve_ik
    from arm_sim.model import ArmModel
    from hybrid_bringup.scenario import load_scenario

    if samples < 3:
        raise ValueError(f'samples: expected >= 3, got {samples}')
    scenario = load_scenario(name)
    traj = scenario.leader.trajectory
    if duration is None:
        omega = getattr(traj, 'angular_velocity', 0.0)
        duration = 2 * math.pi / abs(omega) if omega else 1.0
    duration = _positive(duration, 'duration')
    q, _, axis = contact_configuration(scenario, contact, operating_force)
    model = ArmModel(scenario.robot)
    contact = contact or ContactSpec()
    _, _, delta_star = contact.linearise(operating_force)
    normal = np.asarray(scenario.wall.normal, dtype=float)
    t = np.linspace(0.0, duration, samples)
    w = np.empty(samples)
    for i, ti in enumerate(t):
        pose = np.array(traj.sample(float(ti))[0], dtype=float)
        pose[axis] = (scenario.wall.offset + delta_star) * normal[axis]
        q = solve_ik(model, pose, q)
        w[i] = mobility_along_normal(model, q, axis)
    return {'t': t, 'w': w, 'wdot': np.gradient(w, t)}


# --------------------------------------------------------------------------------------------
# stability-region figure
# --------------------------------------------------------------------------------------------
def stability_region_grid(w: float, kfd: float, damping: float, period: float, delay_steps: int,
                          kfp_values: np.ndarray, k_values: np.ndarray) -> np.ndarray:
    """Spectral radius on a (k, K_fp) grid: out[i, j] for k_values[i], kfp_values[j]."""
    out = np.empty((len(k_values), len(kfp_values)))
    for i, k in enumerate(k_values):
        plant = plant_discretisation(w, k, damping, period)
        for j, kfp in enumerate(kfp_values):
            out[i, j] = spectral_radius(force_axis_discrete_matrix(w, kfp, kfd, k, damping, period, delay_steps,
                                                                   plant=plant))
    return out


def plot_stability_region(path: str, w: float, kfd: float = THESIS_KFD, damping: float = DEFAULT_DAMPING,
                          period: float = DEFAULT_PERIOD, delays: Sequence[int] = (0, 1),
                          point: tuple[float, float] = (THESIS_KFP, DEFAULT_STIFFNESS),
                          extra_points: Sequence[tuple[float, float, str]] = (), resolution: int = 90) -> None:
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
    ax.set_title(f'Sampled force axis: stable region (shaded, delay {delays[0]})\n'
                 f'w = {w:.4f} 1/kg, K_fd = {kfd:g}, d = {damping:g} N s/m, T = {period * 1e3:g} ms', fontsize=10)
    ax.grid(True, which='both', alpha=0.25)
    ax.legend(loc='lower left', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------
def _fmt_poles(poles: Sequence[complex]) -> str:
    return ', '.join(f'{p.real:.4g}{p.imag:+.4g}j' for p in poles)


def format_report(r: ForceAxisReport) -> str:
    lines = [
        'Force axis of the hybrid controller (thesis 4.45) along the wall normal',
        f'  mobility w = e_n^T W e_n      : {r.w:.6g} 1/kg  ({r.w_source})',
        f'  gains                         : K_fp = {r.kfp:g}, K_fd = {r.kfd:g} 1/s',
    ]
    if r.contact == 'repulsive':
        lines.append(f'  contact                       : repulsive, linearised at F = {r.operating_force:g} N, '
                     f'rho* = {-r.operating_penetration * 1e3:.4g} mm: k_loc = {r.stiffness:.6g} N/m, d = 0')
    else:
        lines.append(f'  contact                       : spring_damper k = {r.stiffness:.6g} N/m, '
                     f'd = {r.damping:g} N s/m (delta* = {r.operating_penetration * 1e3:.4g} mm at '
                     f'{r.operating_force:g} N)')
    lines += [
        f'  sampling                      : T = {r.period:g} s, ZOH, force delay {r.delay_steps} step(s)'
        + (' (state delayed too)' if r.delay_state else ''),
        f'continuous closed-loop poles    : {_fmt_poles(r.continuous_poles)}  '
        f'(s^2 + {r.kfd + r.w * r.kfp * r.damping:.6g} s + {r.w * r.kfp * r.stiffness:.6g})',
        f'  2% settling (continuous)      : {r.continuous_settling_time:.4g} s',
        f'discrete poles (exact ZOH)      : {_fmt_poles(r.discrete_poles)}',
        f'  equivalent ln(z)/T            : {_fmt_poles(r.equivalent_continuous_poles)}',
        f'  spectral radius               : {r.spectral_radius:.6f}',
        f'  stable                        : {"yes" if r.stable else "NO"}',
        f'  2% settling (discrete)        : {r.discrete_settling_time:.4g} s',
        f'free-space approach speed       : {r.approach_speed:.4g} m/s  (w K_fp F_d / K_fd, F_d = '
        f'{r.operating_force:g} N)',
    ]
    for delay, kmax in r.k_max_by_delay.items():
        tag = ' <- this case' if delay == r.delay_steps else ''
        lines.append(f'largest stable stiffness k_max : {"none found" if kmax is None else f"{kmax:.6g} N/m"} '
                     f'(delay {delay}, d = {r.damping:g}){tag}')
    lines.append('  rule of thumb (delay 0)       : 2 (K_fd / (w (K_fp - 1)) + d) / T = '
                 f'{r.k_max_rule_of_thumb:.6g} N/m')
    if r.contact == 'repulsive':
        fmax = r.max_stable_force
        lines.append(f'largest stable operating force : {"none found" if fmax is None else f"{fmax:.4g} N"} '
                     f'(k_loc(F) = k_max, delay {r.delay_steps}, at this w)')
    gm = r.gain_margin
    lines.append(f'gain margin on K_fp            : {"none found" if gm is None else f"{gm:.4g}"}'
                 + ('' if gm is None else f'  (unstable above K_fp = {gm * r.kfp:.4g})'))
    if r.impact_first_sample_force is not None:
        lines.append(f'impact, first period after touch: {r.impact_first_sample_force:.4g} N max (arm inertia 1/w '
                     f'at {r.approach_speed:.3g} m/s; ~ v0 (d + k T) = '
                     f'{r.approach_speed * (r.damping + r.stiffness * r.period):.4g} N)')
    if r.impact_peak_force_range is not None:
        lo, hi = r.impact_peak_force_range
        lines.append(f'impact peak, reduced 1-D loop   : {lo:.4g} .. {hi:.4g} N over the contact phase '
                     f'(F_d = {r.operating_force:g} N)')
    return '\n'.join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='stability',
        description='Stability of the hybrid controller\'s force axis (thesis 4.45) on a wall:\n'
                    '  continuous poles of s^2 + (K_fd + w K_fp d) s + w K_fp k; the exact zero-order-hold\n'
                    '  sampled-data loop (contact force acting continuously, measured force fed forward and held,\n'
                    '  optional force delay); spectral radius; free-space approach speed; the largest stable wall\n'
                    '  stiffness k_max (bisection); the gain margin on K_fp; impact-force estimates.\n'
                    'Theory and checks: docs/stability.md, test/test_stability.py.',
        epilog='Examples:\n  stability                                 # thesis gains, spring_damper k=1e4, '
               'w from const_step\n  stability --stiffness 1e5 --delay-steps 1\n'
               '  stability --contact repulsive --eta 1.4e-6 --force 10\n'
               '  stability --plot docs/img/stability_region.png --json',
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--kfp', type=float, default=THESIS_KFP, help='force gain K_fp on the normal axis (default 10, '
                   'Table A.3 y)')
    p.add_argument('--kfd', type=float, default=THESIS_KFD, help='force-axis damping K_fd [1/s] (default 40, '
                   'Table A.3 y)')
    p.add_argument('--contact', choices=('spring_damper', 'repulsive'), default='spring_damper',
                   help='wall model (default spring_damper)')
    p.add_argument('--stiffness', type=float, default=DEFAULT_STIFFNESS, help='spring_damper k [N/m] (default 1e4)')
    p.add_argument('--damping', type=float, default=DEFAULT_DAMPING, help='spring_damper d [N s/m] (default 50)')
    p.add_argument('--eta', type=float, default=DEFAULT_ETA, help='repulsive eta [N m^3] (default 2e-3, as shipped)')
    p.add_argument('--rho0', type=float, default=DEFAULT_RHO0, help='repulsive distance of influence [m] '
                   '(default 0.05)')
    p.add_argument('--rho-min', type=float, default=DEFAULT_RHO_MIN, help='repulsive tangent-continuation '
                   'distance [m] (default 1e-3)')
    p.add_argument('--force', type=float, default=DEFAULT_FORCE,
                   help='operating force F_d [N]: linearisation point (repulsive), equilibrium penetration and '
                        'approach speed (default 10)')
    p.add_argument('--w', type=float, default=None,
                   help='mobility w = e_y^T J_a M^-1 J^T e_y [1/kg]; default: computed from the model at '
                        '--scenario\'s contact configuration')
    p.add_argument('--scenario', default='const_step',
                   help='scenario whose contact configuration gives w when --w is not given: the IK of the '
                        'leader\'s reference pose at t = 0, moved along the wall normal to the equilibrium at '
                        '--force (default const_step)')
    p.add_argument('--period', type=float, default=DEFAULT_PERIOD, help='control period T [s] (default 0.01)')
    p.add_argument('--delay-steps', type=int, default=0,
                   help='age of the force measurement in control periods (default 0; the graph may add 1)')
    p.add_argument('--delay-state', action='store_true', help='delay the velocity measurement by the same '
                   'number of steps (default: only the force is delayed)')
    p.add_argument('--plot', metavar='FILE', default=None,
                   help='write a PNG of the stable region over (K_fp, k), log axes, boundaries for delay 0 and '
                        '1, the operating point marked')
    p.add_argument('--trajectory', action='store_true',
                   help='also sample w along --scenario\'s leader reference (one circle period; IK at the contact '
                        'equilibrium) and print its range, max |dw/dt|, max (dw/dt)/w and the slow-variation '
                        'bounds of the continuous and sampled loops')
    p.add_argument('--json', action='store_true', help='print the figures as one JSON object instead of text')
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        contact = ContactSpec(args.contact, args.stiffness, args.damping, args.eta, args.rho0, args.rho_min)
        if args.w is not None:
            w, source, q = args.w, 'given by --w', None
        else:
            w, q, pose = scenario_mobility(args.scenario, contact, args.force)
            source = (f'model at {args.scenario} contact pose '
                      f'[{", ".join(f"{v:.4g}" for v in pose)}]')
        report = analyse_force_axis(w, args.kfp, args.kfd, contact, args.force, args.period, args.delay_steps,
                                    args.delay_state, source)
        trajectory = None
        if args.trajectory:
            tr = mobility_along_trajectory(args.scenario, contact=contact, operating_force=args.force)
            w_lo, w_hi = float(tr['w'].min()), float(tr['w'].max())
            trajectory = {
                'scenario': args.scenario, 'duration_s': float(tr['t'][-1]), 'w_min': w_lo, 'w_max': w_hi,
                'max_abs_wdot': float(np.max(np.abs(tr['wdot']))),
                'max_relative_rate': float(np.max(tr['wdot'] / tr['w'])),
                'relative_rate_bound_continuous': relative_rate_bound(w_lo, w_hi, args.kfp, args.kfd,
                                                                      report.stiffness, report.damping),
                'max_dw_per_step_observed': float(np.max(np.abs(tr['wdot']))) * args.period,
                'dw_per_step_bound_sampled': sampled_rate_bound(w_lo, w_hi, args.kfp, args.kfd, report.stiffness,
                                                                report.damping, args.period, args.delay_steps),
                'k_max_at_w_max': max_stable_stiffness(w_hi, args.kfp, args.kfd, report.damping, args.period,
                                                       args.delay_steps, args.delay_state),
            }
        if args.plot:
            extra = [] if args.contact == 'repulsive' else [(args.kfp, 1e5, 'k = 1e5')]
            plot_stability_region(args.plot, w, args.kfd, report.damping, args.period,
                                  sorted({0, 1, args.delay_steps}), (args.kfp, report.stiffness), extra)
    except ValueError as exc:  # includes ConfigError, UnreachablePoseError
        print(f'error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        out = report.to_json()
        if q is not None:
            out['contact_configuration_q'] = [float(v) for v in q]
        if args.plot:
            out['plot'] = args.plot
        if trajectory is not None:
            out['trajectory'] = trajectory
        print(json.dumps(out, indent=2))
    else:
        print(format_report(report))
        if trajectory is not None:
            tr = trajectory
            print(f'w along {tr["scenario"]} ({tr["duration_s"]:.3g} s)  : {tr["w_min"]:.5g} .. {tr["w_max"]:.5g} '
                  f'1/kg, max |dw/dt| = {tr["max_abs_wdot"]:.3g}, max (dw/dt)/w = {tr["max_relative_rate"]:.3g} 1/s')
            print(f'  continuous bound on (dw/dt)/w: {tr["relative_rate_bound_continuous"]:.4g} 1/s')
            print(f'  sampled bound on |dw| per step: {tr["dw_per_step_bound_sampled"]:.4g} '
                  f'(observed {tr["max_dw_per_step_observed"]:.3g})')
            km = tr['k_max_at_w_max']
            print(f'  k_max at w_max               : {"none found" if km is None else f"{km:.6g} N/m"}')
        if args.plot:
            print(f'stable-region plot written to {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
