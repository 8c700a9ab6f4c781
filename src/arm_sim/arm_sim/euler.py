"""Roll-pitch-yaw (ZYX) Euler angles of the thesis, eq. 4.4-4.6.

Θ = [φ, θ, ψ] with R(Θ) = Rz(φ) Ry(θ) Rx(ψ) and ω = B(Θ) Θ̇. The representation is singular at
θ = ±π/2 (cos θ = 0); callers get :class:`EulerSingularityError` or a damped inverse, never NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import overload

import numpy as np

TWO_PI = 2.0 * math.pi

MIN_COS_THETA = 1e-3
"""|cos θ| below which B(Θ) (4.6) counts as singular: the raise threshold of the representation.

B^-1 has entries up to 1/|cos θ| (at most 1000 here, θ within 0.057° of ±π/2); below this every use
of B^-1 (the law's J_a, the leader's Ẋ_l, Ẍ_l, the task-space kinematics) raises
:class:`EulerSingularityError` instead of returning a number. It is the default of the scenario
key ``follower.min_cos_theta`` and of every ``min_cos_theta`` argument. The follower's safety layer
acts earlier, at :data:`EULER_GUARD_COS`."""

EULER_GUARD_COS = 0.02
"""|cos θ| below which the follower's safety layer holds: its default ``euler_guard_cos``.

20 × :data:`MIN_COS_THETA`: θ within 1.15° of ±π/2, where B^-1's entries are at most 50. A leader
pose in this band is replaced by the last synchronized one (as for a stale leader), a follower pose
in it by the joint hold back to the last configuration outside it. The safety layer treats
:class:`EulerSingularityError` (|cos θ| < :data:`MIN_COS_THETA`, inside the band) the same way, so
the band only makes the hold start while B^-1's gain is still moderate; ``euler_guard_cos = 0``
leaves only the raise."""


class EulerSingularityError(ArithmeticError):
    """|cos θ| fell below the configured limit (default :data:`MIN_COS_THETA`): B(Θ) (4.6) is (nearly) singular."""


def rotation_zyx(theta: np.ndarray) -> np.ndarray:
    """R(Θ) = Rz(φ) Ry(θ) Rx(ψ), eq. 4.4."""
    phi, th, psi = theta
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cf * ct, -sf * cp + cf * st * sp, sf * sp + cf * st * cp],
            [sf * ct, cf * cp + sf * st * sp, -cf * sp + sf * st * cp],
            [-st, ct * sp, ct * cp],
        ]
    )


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: np.ndarray) -> np.ndarray | float: ...
def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap to (-π, π]; used for every angle *error*."""
    if isinstance(a, float):
        return a - TWO_PI * math.ceil((a - math.pi) / TWO_PI)
    out = np.asarray(a, dtype=float)
    wrapped = out - TWO_PI * np.ceil((out - math.pi) / TWO_PI)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def euler_zyx(rotation: np.ndarray, previous: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """Θ from R (inverse of 4.4), continuous against ``previous``.

    The principal branch has θ ∈ [-π/2, π/2]. With ``previous`` given, φ and ψ are shifted by
    multiples of 2π to lie within π of the previous values, so a trajectory through ψ = ±π stays
    continuous (no 2π jumps). θ never wraps on the principal branch.
    """
    r = rotation
    return np.array(
        euler_zyx_entries(float(r[0, 0]), float(r[1, 0]), float(r[2, 0]), float(r[2, 1]), float(r[2, 2]), previous)
    )


def euler_zyx_entries(
    r00: float, r10: float, r20: float, r21: float, r22: float, previous: Sequence[float] | np.ndarray | None = None
) -> tuple[float, float, float]:
    """:func:`euler_zyx` from the five entries of R it reads, on floats (the per-step path)."""
    theta = math.atan2(-r20, math.hypot(r00, r10))
    phi = math.atan2(r10, r00)
    psi = math.atan2(r21, r22)
    if previous is not None:
        p0, p2 = float(previous[0]), float(previous[2])
        phi = p0 + wrap_angle(phi - p0)
        psi = p2 + wrap_angle(psi - p2)
    return phi, theta, psi


def checked_cos_theta(theta: float, min_cos_theta: float = MIN_COS_THETA) -> float:
    """cos θ, or :class:`EulerSingularityError` when |cos θ| < ``min_cos_theta`` (B of 4.6 singular)."""
    ct = math.cos(theta)
    if abs(ct) < min_cos_theta:
        raise EulerSingularityError(f'Euler representation singular: |cos(theta)| = {abs(ct):.2e} < {min_cos_theta:g}')
    return ct


# --- the per-step scalar core (floats, no arrays): B^-1 and Ḃ of 4.6 from cos/sin of φ and θ ---------


def euler_trig(
    phi: float, theta: float, min_cos_theta: float = MIN_COS_THETA
) -> tuple[float, float, float, float, float]:
    """cos φ, sin φ, cos θ, sin θ, tan θ: every trigonometric entry of B and B^-1 (4.6).

    cos θ is checked first (:func:`checked_cos_theta`), so this raises :class:`EulerSingularityError`
    where B^-1 does not exist."""
    ct = checked_cos_theta(theta, min_cos_theta)
    st = math.sin(theta)
    return math.cos(phi), math.sin(phi), ct, st, st / ct


def b_inverse_entries(cf: float, sf: float, ct: float, tt: float) -> tuple[float, float, float, float, float, float]:
    """The six non-constant entries of B^-1 (4.6), row by row: (0,0), (0,1), (1,0), (1,1), (2,0), (2,1).

    B^-1 = [[cφ tθ, sφ tθ, 1], [-sφ, cφ, 0], [cφ / cθ, sφ / cθ, 0]] (tθ = tan θ)."""
    return cf * tt, sf * tt, -sf, cf, cf / ct, sf / ct


def b_inverse_times(
    cf: float, sf: float, ct: float, tt: float, x0: float, x1: float, x2: float
) -> tuple[float, float, float]:
    """B^-1 x (4.6) as three floats, e.g. Θ̇ = B^-1 ω (4.5)."""
    return cf * tt * x0 + sf * tt * x1 + x2, -sf * x0 + cf * x1, (cf * x0 + sf * x1) / ct


def b_dot_times(
    cf: float, sf: float, ct: float, st: float, dphi: float, dth: float, dpsi: float
) -> tuple[float, float, float]:
    """Ḃ(Θ, Θ̇) Θ̇ (B of 4.6) from cos/sin of φ and θ and Θ̇, as three floats."""
    return (
        -cf * dphi * dth + (-sf * ct * dphi - cf * st * dth) * dpsi,
        -sf * dphi * dth + (cf * ct * dphi - sf * st * dth) * dpsi,
        -ct * dth * dpsi,
    )


def euler_acceleration_entries(
    cf: float,
    sf: float,
    ct: float,
    st: float,
    tt: float,
    dphi: float,
    dth: float,
    dpsi: float,
    a0: float,
    a1: float,
    a2: float,
) -> tuple[float, float, float]:
    """Θ̈ = B^-1 (ω̇ - Ḃ Θ̇) (the derivative of 4.5) as three floats, from :func:`euler_trig`'s five
    entries, Θ̇ = (φ̇, θ̇, ψ̇) and ω̇ = (a0, a1, a2) (flat floats: this runs twice per control step)."""
    b0, b1, b2 = b_dot_times(cf, sf, ct, st, dphi, dth, dpsi)  # Ḃ Θ̇
    return b_inverse_times(cf, sf, ct, tt, a0 - b0, a1 - b1, a2 - b2)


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
    return np.array(
        [
            [0.0, -cf * dphi, -sf * ct * dphi - cf * st * dth],
            [0.0, -sf * dphi, cf * ct * dphi - sf * st * dth],
            [0.0, 0.0, -ct * dth],
        ]
    )


def b_matrix_inverse(theta: np.ndarray, min_cos_theta: float = MIN_COS_THETA) -> np.ndarray:
    """B(Θ)^-1 (4.6) in closed form; raises :class:`EulerSingularityError` when |cos θ| < ``min_cos_theta``."""
    cf, sf, ct, _, tt = euler_trig(theta[0], theta[1], min_cos_theta)
    b00, b01, b10, b11, b20, b21 = b_inverse_entries(cf, sf, ct, tt)
    # Rows: φ̇, θ̇, ψ̇ from ω.
    return np.array(
        [
            [b00, b01, 1.0],
            [b10, b11, 0.0],
            [b20, b21, 0.0],
        ]
    )
