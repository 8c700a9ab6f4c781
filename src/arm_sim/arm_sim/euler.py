"""Roll-pitch-yaw (ZYX) Euler angles of the thesis, eq. 4.4-4.6.

Θ = [φ, θ, ψ] with R(Θ) = Rz(φ) Ry(θ) Rx(ψ) and ω = B(Θ) Θ̇. The representation is singular at
θ = ±π/2 (cos θ = 0); callers get :class:`EulerSingularityError` or a damped inverse, never NaN.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


class EulerSingularityError(ArithmeticError):
    """|cos θ| fell below the configured limit: B(Θ) (4.6) is (nearly) singular."""


def rotation_zyx(theta: np.ndarray) -> np.ndarray:
    """R(Θ) = Rz(φ) Ry(θ) Rx(ψ), eq. 4.4."""
    phi, th, psi = theta
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [cf * ct, -sf * cp + cf * st * sp, sf * sp + cf * st * cp],
        [sf * ct, cf * cp + sf * st * sp, -cf * sp + sf * st * cp],
        [-st, ct * sp, ct * cp],
    ])


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap to (-π, π]; used for every angle *error*."""
    if isinstance(a, float):
        return a - TWO_PI * math.ceil((a - math.pi) / TWO_PI)
    out = np.asarray(a, dtype=float)
    wrapped = out - TWO_PI * np.ceil((out - math.pi) / TWO_PI)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def euler_zyx(rotation: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """Θ from R (inverse of 4.4), continuous against ``previous``.

    The principal branch has θ ∈ [-π/2, π/2]. With ``previous`` given, φ and ψ are shifted by
    multiples of 2π to lie within π of the previous values, so a trajectory through ψ = ±π stays
    continuous (no 2π jumps). θ never wraps on the principal branch.
    """
    r = rotation
    return np.array(euler_zyx_entries(float(r[0, 0]), float(r[1, 0]), float(r[2, 0]), float(r[2, 1]),
                                      float(r[2, 2]), previous))


def euler_zyx_entries(r00: float, r10: float, r20: float, r21: float, r22: float,
                      previous=None) -> tuple[float, float, float]:
    """:func:`euler_zyx` from the five entries of R it reads, on floats (the per-step path)."""
    theta = math.atan2(-r20, math.hypot(r00, r10))
    phi = math.atan2(r10, r00)
    psi = math.atan2(r21, r22)
    if previous is not None:
        p0, p2 = float(previous[0]), float(previous[2])
        phi = p0 + wrap_angle(phi - p0)
        psi = p2 + wrap_angle(psi - p2)
    return phi, theta, psi


def checked_cos_theta(theta: float, min_cos_theta: float) -> float:
    """cos θ, or :class:`EulerSingularityError` when |cos θ| < ``min_cos_theta`` (B of 4.6 singular)."""
    ct = math.cos(theta)
    if abs(ct) < min_cos_theta:
        raise EulerSingularityError(f'Euler representation singular: |cos(theta)| = {abs(ct):.2e} < {min_cos_theta:g}')
    return ct


def b_dot_times(cf: float, sf: float, ct: float, st: float, dphi: float, dth: float,
                dpsi: float) -> tuple[float, float, float]:
    """Ḃ(Θ, Θ̇) Θ̇ (B of 4.6) from cos/sin of φ and θ and Θ̇, as three floats."""
    return (-cf * dphi * dth + (-sf * ct * dphi - cf * st * dth) * dpsi,
            -sf * dphi * dth + (cf * ct * dphi - sf * st * dth) * dpsi,
            -ct * dth * dpsi)


def b_matrix(theta: np.ndarray) -> np.ndarray:
    """B(Θ) of eq. 4.6: ω = B Θ̇."""
    phi, th, _ = theta
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    return np.array([[0.0, -sf, cf * ct], [0.0, cf, sf * ct], [1.0, 0.0, -st]])


def b_matrix_dot(theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """dB/dt along Θ̇ (needed for J̇_a q̇)."""
    phi, th, _ = theta
    dphi, dth, _ = theta_dot
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    return np.array([
        [0.0, -cf * dphi, -sf * ct * dphi - cf * st * dth],
        [0.0, -sf * dphi, cf * ct * dphi - sf * st * dth],
        [0.0, 0.0, -ct * dth],
    ])


def b_matrix_inverse(theta: np.ndarray, min_cos_theta: float = 1e-3) -> np.ndarray:
    """B(Θ)^-1 in closed form; raises :class:`EulerSingularityError` when |cos θ| < ``min_cos_theta``."""
    phi, th, _ = theta
    ct = checked_cos_theta(th, min_cos_theta)
    cf, sf = math.cos(phi), math.sin(phi)
    tt = math.sin(th) / ct
    # Rows: φ̇, θ̇, ψ̇ from ω.
    return np.array([
        [cf * tt, sf * tt, 1.0],
        [-sf, cf, 0.0],
        [cf / ct, sf / ct, 0.0],
    ])
