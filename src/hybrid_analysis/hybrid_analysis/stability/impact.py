"""The nonlinear 1-D sampled loop (unilateral contact, repulsive field) and the impact force bounds.

The linear model holds only near the operating point; impacts and bouncing need the real wall:
:func:`simulate_force_axis` integrates the reduced sampled loop with it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from hybrid_analysis.stability.model import (
    DEFAULT_PERIOD,
    approach_speed,
    check_delay,
    check_positive,
    plant_discretisation,
)
from hybrid_analysis.stability.wall import ContactSpec


def simulate_force_axis(
    w: float,
    kfp: float,
    kfd: float,
    contact: ContactSpec,
    force_desired: Callable[[float], float] | float,
    duration: float,
    delta0: float,
    velocity0: float = 0.0,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    substeps: int = 20,
) -> dict[str, np.ndarray]:
    """The reduced 1-D sampled-data loop with the real (unilateral / nonlinear) wall.

    ÿ = v_k - w F(δ, ẏ) between samples (RK4, ``substeps`` per period), v_k as in the module
    docstring with F sampled at t_k (D periods old). Returns per-sample arrays t, delta, velocity,
    force (the measured force at each sample).
    """
    w = check_positive(w, 'w (mobility e_y^T W e_y)')
    kfp, kfd = check_positive(kfp, 'kfp'), check_positive(kfd, 'kfd')
    duration, period = check_positive(duration, 'duration'), check_positive(period, 'period')
    delay = check_delay(delay_steps)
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
            delta, vel = (delta + h * vel + h * h / 6.0 * (a1 + a2 + a3), vel + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4))
        if not (math.isfinite(delta) and math.isfinite(vel)):
            raise ArithmeticError('simulate_force_axis: state became non-finite')
    return {'t': t_out, 'delta': d_out, 'velocity': v_out, 'force': f_out}


def impact_first_sample_force(
    w: float, contact_speed: float, stiffness: float, damping: float, period: float = DEFAULT_PERIOD, points: int = 200
) -> float:
    """Largest spring_damper force during the first control period after touching the wall.

    Until the next sample the controller still holds the free-space command (at terminal speed
    u = 0, feed-forward F = 0), so the arm meets the wall with its *physical* inertia 1/w:
    F(τ) = [k, d] e^{Aτ} [0, v0], τ in [0, T]. For small √(wk) T this is ≈ v0 (d + k T), the
    worst case over the contact phase; later samples react through K_fp (see docs/stability.md).
    """
    v0 = check_positive(contact_speed, 'contact_speed')
    taus = np.linspace(period / points, period, points)
    row, x0 = np.array([stiffness, damping]), np.array([0.0, v0])
    return float(max(damping * v0, *(row @ plant_discretisation(w, stiffness, damping, tau)[0] @ x0 for tau in taus)))


def impact_peak_force(
    w: float,
    kfp: float,
    kfd: float,
    contact: ContactSpec,
    force_desired: float,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    phases: int = 10,
    duration: float = 1.0,
) -> tuple[float, float]:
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
        r = simulate_force_axis(
            w, kfp, kfd, contact, force_desired, duration, start - phase * v0 * period, v0, period, delay_steps
        )
        peaks.append(float(r['force'].max()))
    return min(peaks), max(peaks)
