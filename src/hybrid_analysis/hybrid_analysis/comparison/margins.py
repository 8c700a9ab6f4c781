"""The linear sampled-data check of every law's normal axis (the report's margin table).

The plant between two samples is the stability tool's force-axis model
(:func:`hybrid_analysis.stability.model.plant_discretisation`, exact zero-order hold): x = [y, ẏ],
y the penetration deviation, ÿ = u_k - w (k y + d ẏ), w = e_n^T J_a M^-1 J^T e_n. What differs
between the laws is only the held command u_k (:func:`normal_axis_command`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from arm_sim.contact import WallConfig
from arm_sim.model import ArmModel
from hybrid_bringup.scenario import load_scenario
from hybrid_follower.controller_params import controller_parameters, tuning_inputs, tuning_rule, wall_stiffness_at

from hybrid_analysis.comparison.cases import CASES, LPF_HZ, case_scenario, law_of
from hybrid_analysis.stability.model import THESIS_KFD, THESIS_KFP, plant_discretisation
from hybrid_analysis.stability.wall import DEFAULT_DAMPING

MODELLED_LAWS = ('hybrid_thesis', 'yoshikawa', 'raibert_craig', 'parallel', 'impedance', 'admittance')
"""The laws :func:`normal_axis_command` models (the margin table shows – for any other)."""

INTEGRAL_LAWS = ('yoshikawa', 'raibert_craig', 'parallel')
"""The laws with a force integrator (its state z enters their normal-axis loop)."""

MARGIN_ROWS: tuple[tuple[str, float | None, float, float, float | None], ...] = (
    ('default wall, F = 10 N', None, 10.0, 1.0, 1.0),
    ('default wall, F = 20 N', None, 20.0, 1.0, 1.0),
    ('default wall, 20 N, model masses −10 %', None, 20.0, 0.9, 1.0),
    (f'default wall, 20 N, {LPF_HZ:g} Hz low-pass', None, 20.0, 1.0, None),
    ('spring wall k = 1e3, d = 50', 1e3, 20.0, 1.0, 1.0),
    ('spring wall k = 1e4, d = 50', 1e4, 20.0, 1.0, 1.0),
    ('spring wall k = 1e5, d = 50', 1e5, 20.0, 1.0, 1.0),
)
"""The margin table's rows: (label, spring-wall k or None for the default wall, F_d, model mass scale,
filter coefficient α or None for the :data:`~hybrid_analysis.comparison.cases.LPF_HZ` low-pass)."""


def normal_axis_command(
    law: str, p: dict[str, Any], w: float, s: float, y: float, v: float, f: float, z: float
) -> float:
    """The law's held normal-axis acceleration command u_k at penetration y, velocity v, filtered force f and
    force integral z (the part through the controller's inverse dynamics scaled by s = M_hat / M; the
    measured-force cancellation J^T F gives + w f where a law has it; admittance with ``inner_loop: ideal``
    = impedance; its joint servo has its own states: :func:`normal_axis_spectral_radius`)."""
    n = 1
    law = law_of(law)
    if law == 'hybrid_thesis':
        return -w * THESIS_KFP * f - s * THESIS_KFD * v + w * f  # Table A.3 K_fp, K_fd on y (4.32)
    if law == 'yoshikawa':
        return -s * p['K_fd'][n] * v + w * (-p['K_fP'][n] * f + p['K_fI'][n] * z)
    if law == 'raibert_craig':
        return w * (-p['D_f'][n] * v - p['K_fP'][n] * f + p['K_fI'][n] * z)
    if law == 'parallel':
        return s * (-p['K_D'][n] * v - p['K_P'][n] * y + p['K_P'][n] * (-p['C_P'][n] * f + p['C_I'][n] * z)) + w * f
    if law in ('impedance', 'admittance'):
        m, dd, kk = (p['M_d'], p['D_d'], p['K_d']) if law == 'impedance' else (p['M_a'], p['D_a'], p['K_a'])
        return s * (-dd[n] * v - kk[n] * y - f) / m[n] + w * f
    raise ValueError(law)


def normal_axis_spectral_radius(
    law: str,
    p: dict[str, Any],
    w: float,
    k: float,
    d: float,
    period: float,
    model_scale: float = 1.0,
    alpha: float = 1.0,
) -> float:
    """Spectral radius of the normal-axis loop linearised at a contact equilibrium (< 1: stable).

    Plant between samples: the exact ZOH (Φ, Γ) of ÿ = u_k - w (k y + d ẏ) (module docstring); the
    sensor samples F_k = k y_k + d ẏ_k through a first-order filter f_k = f_(k-1) + alpha (F_k - f_(k-1));
    integrators z_(k+1) = z_k - T f_k are used at k+1 as in BoundedIntegrator; u_k from
    :func:`normal_axis_command`.
    """
    phi, gamma = plant_discretisation(w, k, d, period)
    servo = law_of(law) == 'admittance' and p.get('inner_loop') == 'joint_pd'

    def step(x: np.ndarray) -> np.ndarray:
        y, v, f_prev, z, off, off_v = x
        f = f_prev + alpha * (k * y + d * v - f_prev)
        z_next = z - period * f
        if servo:  # admittance filter (Δ, Δ̇) driven by -f, joint PD + Δ̈ feed-forward through M_c (no J^T F)
            acc = (-f - p['D_a'][1] * off_v - p['K_a'][1] * off) / p['M_a'][1]
            om, ze = p['inner_omega'], p['inner_zeta']
            u = model_scale * (acc + om * om * (off - y) + 2.0 * ze * om * (off_v - v))
            off, off_v = off + period * off_v + 0.5 * period * period * acc, off_v + period * acc
        else:
            u = normal_axis_command(law, p, w, model_scale, y, v, f, z_next)
        state = phi @ np.array([y, v]) + gamma * u
        return np.array([state[0], state[1], f, z_next, off, off_v])

    a = np.column_stack([step(e) for e in np.eye(6)])
    keep = [0, 1, 2] + ([3] if law_of(law) in INTEGRAL_LAWS else []) + ([4, 5] if servo else [])
    return float(max(abs(np.linalg.eigvals(a[np.ix_(keep, keep)]))))


def _equilibrium_force(law: str, f_d: float, params: dict[str, dict[str, Any]], wall: WallConfig, w: float) -> float:
    """Impedance/admittance press harder: F = F_d + K (y_l - y) with y_l on the wall plane, y_l - y = ρ(F)
    (the admittance's joint servo yields c F more, c = w / ω²: F = F_d + K (ρ(F) - c F))."""
    if law_of(law) not in ('impedance', 'admittance'):
        return f_d
    p = params[law]
    kk = p['K_d' if law_of(law) == 'impedance' else 'K_a'][1]
    c = w / p['inner_omega'] ** 2 if p.get('inner_loop') == 'joint_pd' else 0.0
    lo, hi = 0.0, f_d + kk * wall.rho0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid < f_d + kk * (wall_stiffness_at(wall, mid)[0] - c * mid) else (lo, mid)
    return 0.5 * (lo + hi)


def _tuning_point() -> tuple[float, float, WallConfig]:
    """(w at the tuning pose, control period, the default wall) of config/controllers.yaml's tuning rule."""
    tune = tuning_inputs()
    sc = load_scenario(tune['scenario'])
    rule = tuning_rule(
        ArmModel(sc.robot), sc, np.array(tune['contact_pose_guess'], dtype=float), float(tune['integral_fraction'])
    )
    return rule['w'], sc.control_period, sc.wall


def tuning_point_mobility() -> float:
    """w = e_n^T J_a M^-1 J^T e_n at the tuning pose of config/controllers.yaml's rule [1/kg]."""
    return _tuning_point()[0]


def margin_table(controllers: list[str]) -> list[str]:
    """Report lines: the linear check at the tuning pose for the default wall and the spring walls."""
    w, period, wall = _tuning_point()
    alpha = 1.0 - math.exp(-2 * math.pi * LPF_HZ * period)
    laws = [c for c in controllers if c != 'position']
    params = {c: controller_parameters(case_scenario(CASES[1], c, None).follower.control) for c in laws}
    lines = [
        '## Linear sampled-data check of the normal axis',
        '',
        'Spectral radius of the normal-axis loop linearised at the contact equilibrium (T = 10 ms, w = '
        f'{w:.4f} 1/kg at the tuning pose; < 1 stable; model in `normal_axis_spectral_radius`). Impedance and '
        'admittance are evaluated at their own equilibrium force (they press harder than F_d on the default '
        'wall).',
        '',
        '| condition | ' + ' | '.join(laws) + ' |',
        '|---|' + '---|' * len(laws),
    ]
    for label, k_sd, f_d, scale, alph in MARGIN_ROWS:
        cells = []
        for law in laws:
            if law_of(law) not in MODELLED_LAWS:
                cells.append('–')  # no linear model of this law here (its own analysis: docs/stability.md)
                continue
            if k_sd is None:
                k, d = wall_stiffness_at(wall, _equilibrium_force(law, f_d, params, wall, w))[1], 0.0
            else:
                k, d = k_sd, DEFAULT_DAMPING
            r = normal_axis_spectral_radius(law, params[law], w, k, d, period, scale, alpha if alph is None else alph)
            cells.append(f'**{r:.3f}**' if r >= 1.0 else f'{r:.3f}')
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    return lines + ['']
