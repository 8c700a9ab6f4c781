"""Task-space quantities of the thesis: X = [p; Θ] (4.8), J_a (4.11), J̇_a q̇, W (4.17).

Pure numpy on top of :class:`arm_sim.model.ArmTerms`; no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_sim.euler import b_matrix_dot, b_matrix_inverse, euler_zyx, wrap_angle
from arm_sim.model import ArmTerms


@dataclass
class TaskState:
    """Pose, velocity and the analytical-Jacobian terms of one arm state."""

    pose: np.ndarray  # X = [x, y, z, φ, θ, ψ]
    velocity: np.ndarray  # Ẋ = J_a q̇
    analytical_jacobian: np.ndarray  # J_a = diag(I, B^-1) J  (4.11)
    ja_dot_qdot: np.ndarray  # J̇_a q̇
    b_inverse: np.ndarray  # B(Θ)^-1


def euler_acceleration(theta: np.ndarray, theta_dot: np.ndarray, b_inverse: np.ndarray,
                       omega_dot: np.ndarray) -> np.ndarray:
    """Θ̈ = B^-1 (ω̇ - Ḃ Θ̇), from ω = B Θ̇."""
    return b_inverse @ (omega_dot - b_matrix_dot(theta, theta_dot) @ theta_dot)


def task_state(terms: ArmTerms, qd: np.ndarray, previous_euler: np.ndarray | None = None,
               min_cos_theta: float = 1e-3) -> TaskState:
    """X, Ẋ, J_a and J̇_a q̇ of the flange.

    Raises :class:`arm_sim.euler.EulerSingularityError` near θ = ±π/2.
    """
    theta = euler_zyx(terms.rotation, previous_euler)
    b_inv = b_matrix_inverse(theta, min_cos_theta)
    jac = terms.jacobian
    ja = np.empty((6, 6))
    ja[:3] = jac[:3]
    ja[3:] = b_inv @ jac[3:]
    twist = jac @ qd
    theta_dot = b_inv @ twist[3:]
    ja_dot_qdot = np.empty(6)
    ja_dot_qdot[:3] = terms.jdot_qdot[:3]
    # d/dt(B^-1 J_ω) q̇ = B^-1 (J̇_ω q̇ - Ḃ Θ̇)
    ja_dot_qdot[3:] = euler_acceleration(theta, theta_dot, b_inv, terms.jdot_qdot[3:])
    velocity = np.concatenate([twist[:3], theta_dot])
    return TaskState(np.concatenate([terms.position, theta]), velocity, ja, ja_dot_qdot, b_inv)


def mobility_tensor(analytical_jacobian: np.ndarray, mass_matrix: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
    """W = J_a M^-1 J^T (4.17): maps a flange wrench to task-space acceleration."""
    return analytical_jacobian @ np.linalg.solve(mass_matrix, jacobian.T)


def damped_solve(matrix: np.ndarray, rhs: np.ndarray, damping: float) -> np.ndarray:
    """A^T (A A^T + γ I)^-1 b: the damped pseudo-inverse of the thesis (chapter 5) applied to b."""
    if damping == 0.0:
        return np.linalg.solve(matrix, rhs)
    return matrix.T @ np.linalg.solve(matrix @ matrix.T + damping * np.eye(matrix.shape[0]), rhs)


@dataclass(frozen=True)
class RigidTransform:
    """Fixed transform mapping leader-base coordinates into the follower base (= world) frame."""

    rotation: np.ndarray
    translation: np.ndarray

    @classmethod
    def identity(cls) -> RigidTransform:
        return cls(np.eye(3), np.zeros(3))

    @property
    def is_identity(self) -> bool:
        return bool(np.allclose(self.rotation, np.eye(3)) and np.allclose(self.translation, 0.0))


def leader_task_motion(terms: ArmTerms, qd: np.ndarray, qdd: np.ndarray, transform: RigidTransform,
                       previous_euler: np.ndarray | None = None,
                       min_cos_theta: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leader X_l, Ẋ_l, Ẍ_l in the follower's world frame from its measured q, q̇, q̈.

    Ẍ_l = J_a q̈_l + J̇_a q̇_l, with twist and classical acceleration rotated by the fixed
    leader-to-world transform before the Euler-rate conversion.
    """
    rot = transform.rotation
    jac = terms.jacobian
    twist = jac @ qd
    accel = jac @ qdd + terms.jdot_qdot
    rotation = rot @ terms.rotation
    position = rot @ terms.position + transform.translation
    v, w = rot @ twist[:3], rot @ twist[3:]
    a, wd = rot @ accel[:3], rot @ accel[3:]
    theta = euler_zyx(rotation, previous_euler)
    b_inv = b_matrix_inverse(theta, min_cos_theta)
    theta_dot = b_inv @ w
    theta_ddot = euler_acceleration(theta, theta_dot, b_inv, wd)
    return (np.concatenate([position, theta]), np.concatenate([v, theta_dot]), np.concatenate([a, theta_ddot]))


def pose_error(reference: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """X_e = X_ref - X (4.21) with the Euler-angle components wrapped to (-π, π]."""
    err = np.asarray(reference, dtype=float) - pose
    err[3:] = wrap_angle(err[3:])
    return err


def inverse_dynamics_torque(terms: ArmTerms, state: TaskState, u: np.ndarray, damping: float) -> np.ndarray:
    """τ = C q̇ + g + M J_a^-1 (u - J̇_a q̇) (4.29 without the force feed-forward; damped J_a^-1)."""
    return terms.nonlinear + terms.mass_matrix @ damped_solve(state.analytical_jacobian, u - state.ja_dot_qdot, damping)
