"""Task-space quantities of the thesis: X = [p; Θ] (4.8), J_a (4.11), J̇_a q̇ (4.10), W (4.17).

Pure numpy on top of :class:`arm_sim.model.ArmTerms`; no rclpy. These are the array forms every
task-space law uses (the leader's tracking law, the comparison laws, and the readable thesis law
:mod:`hybrid_follower.thesis_law`); ``hybrid_follower.hybrid.HybridController`` has its own scalar
fast path for the same quantities, tested against them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import eigenpy
import numpy as np
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys

from arm_sim.euler import (
    MIN_COS_THETA,
    b_dot_times,
    b_matrix,
    b_matrix_inverse,
    euler_zyx,
    rotation_zyx,
    wrap_angle,
)
from arm_sim.model import ArmTerms

JACOBIAN_DAMPING = 1e-6
"""Default γ of the damped pseudo-inverse J_a^T (J_a J_a^T + γ I)^-1 (thesis chapter 5; ``follower.jacobian_damping``).

Along a direction of singular value σ it scales J_a^-1 by σ² / (σ² + γ) (1 - 1e-4 at σ = 0.1) and
bounds its gain by 1/(2 √γ) = 500. It equals σ_s² of the follower safety layer's default kinematic
guard (σ_s = 1e-3), which raises γ to at least σ_s²: with both defaults the guard only flags."""


@dataclass
class TaskState:
    """Pose, velocity and the analytical-Jacobian terms of one arm state."""

    pose: np.ndarray  # X = [x, y, z, φ, θ, ψ]
    velocity: np.ndarray  # Ẋ = J_a q̇
    analytical_jacobian: np.ndarray  # J_a = diag(I, B^-1) J  (4.11)
    ja_dot_qdot: np.ndarray  # J̇_a q̇
    b_inverse: np.ndarray  # B(Θ)^-1


def _b_dot_times(theta: np.ndarray, theta_dot: np.ndarray) -> tuple[float, float, float]:
    """Ḃ(Θ, Θ̇) Θ̇ as three floats (:func:`arm_sim.euler.b_dot_times` on arrays)."""
    phi, th = float(theta[0]), float(theta[1])
    return b_dot_times(
        math.cos(phi),
        math.sin(phi),
        math.cos(th),
        math.sin(th),
        float(theta_dot[0]),
        float(theta_dot[1]),
        float(theta_dot[2]),
    )


def euler_acceleration(
    theta: np.ndarray, theta_dot: np.ndarray, b_inverse: np.ndarray, omega_dot: np.ndarray
) -> np.ndarray:
    """Θ̈ = B^-1 (ω̇ - Ḃ Θ̇), from ω = B Θ̇."""
    b0, b1, b2 = _b_dot_times(theta, theta_dot)
    return b_inverse @ np.array([omega_dot[0] - b0, omega_dot[1] - b1, omega_dot[2] - b2])


def task_pose(position: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """X = [p; Θ] (4.8)."""
    pose = np.empty(6)
    pose[:3] = position
    pose[3:] = theta
    return pose


def analytical_jacobian(jacobian: np.ndarray, b_inverse: np.ndarray) -> np.ndarray:
    """J_a = diag(I, B^-1) J (4.11): rows [J_v; B^-1 J_ω]."""
    return np.vstack((jacobian[:3], np.dot(b_inverse, jacobian[3:])))


def analytical_jacobian_dot_times(
    jdot_qdot: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, b_inverse: np.ndarray
) -> np.ndarray:
    """J̇_a q̇ = [J̇_v q̇; B^-1 (J̇_ω q̇ - Ḃ Θ̇)] (the q̇ term of 4.10: d/dt(B^-1 J_ω) q̇ from ω = B Θ̇)."""
    out = jdot_qdot.copy()
    out[3:] = euler_acceleration(theta, theta_dot, b_inverse, out[3:])
    return out


def task_state(
    terms: ArmTerms,
    qd: np.ndarray,
    previous_euler: Sequence[float] | np.ndarray | None = None,
    min_cos_theta: float = MIN_COS_THETA,
) -> TaskState:
    """X (4.8), Ẋ = J_a q̇ (4.9), J_a (4.11) and J̇_a q̇ (4.10) of the flange.

    Raises :class:`arm_sim.euler.EulerSingularityError` near θ = ±π/2.
    """
    theta = euler_zyx(terms.rotation, previous_euler)  # Θ from R (inverse of 4.4)
    b_inv = b_matrix_inverse(theta, min_cos_theta)  # B^-1 (4.6)
    ja = analytical_jacobian(terms.jacobian, b_inv)  # 4.11
    velocity = ja @ qd  # Ẋ = [ṗ; Θ̇] (4.9)
    ja_dot_qdot = analytical_jacobian_dot_times(terms.jdot_qdot, theta, velocity[3:], b_inv)
    return TaskState(task_pose(terms.position, theta), velocity, ja, ja_dot_qdot, b_inv)


def mobility_tensor(analytical_jacobian: np.ndarray, mass_matrix: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
    """W = J_a M^-1 J^T (4.17): maps a flange wrench to task-space acceleration."""
    return analytical_jacobian @ np.linalg.solve(mass_matrix, jacobian.T)


_EYE6 = np.eye(6)


def damped_solve(matrix: np.ndarray, rhs: np.ndarray, damping: float) -> np.ndarray:
    """A^T (A A^T + γ I)^-1 b: the damped pseudo-inverse of the thesis (chapter 5) applied to b.

    ``A`` is 6xn: for a redundant arm (n > 6) this is the minimum-norm joint solution, and γ = 0 gives
    the plain pseudo-inverse A^T (A A^T)^-1."""
    if damping == 0.0:
        if matrix.shape[0] == matrix.shape[1]:
            return np.linalg.solve(matrix, rhs)
        return np.dot(matrix.T, np.linalg.solve(np.dot(matrix, matrix.T), rhs))
    eye = _EYE6 if matrix.shape[0] == 6 else np.eye(matrix.shape[0])
    # A A^T + γ I is symmetric positive definite for γ > 0: a Cholesky solve (eigenpy's LLT, ~3x
    # cheaper than numpy's general solve on 6x6).
    return np.dot(matrix.T, eigenpy.LLT(np.dot(matrix, matrix.T) + damping * eye).solve(rhs))


@dataclass(frozen=True)
class RigidTransform:
    """Fixed transform mapping leader-base coordinates into the follower base (= world) frame."""

    rotation: np.ndarray
    translation: np.ndarray
    is_identity: bool = field(init=False)

    def __post_init__(self) -> None:
        identity = bool(np.allclose(self.rotation, np.eye(3)) and np.allclose(self.translation, 0.0))
        object.__setattr__(self, 'is_identity', identity)

    @classmethod
    def identity(cls) -> RigidTransform:
        return cls(np.eye(3), np.zeros(3))


def leader_task_motion(
    rotation: np.ndarray,
    position: np.ndarray,
    twist: np.ndarray,
    accel: np.ndarray,
    transform: RigidTransform,
    previous_euler: Sequence[float] | np.ndarray | None = None,
    min_cos_theta: float = MIN_COS_THETA,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leader X_l, Ẋ_l, Ẍ_l in the follower's world frame from its measured flange motion.

    ``twist`` = J q̇_l and ``accel`` = J q̈_l + J̇ q̇_l (classical) in the leader's base frame
    (:meth:`arm_sim.model.ArmModel.flange_motion`); both are rotated by the fixed leader-to-world
    transform before the Euler-rate conversion, so Ẍ_l = J_a q̈_l + J̇_a q̇_l in world coordinates.
    """
    rot = transform.rotation
    if transform.is_identity:
        world_rotation, world_position = rotation, position
        v, w, a, wd = twist[:3], twist[3:], accel[:3], accel[3:]
    else:
        world_rotation, world_position = rot @ rotation, rot @ position + transform.translation
        v, w, a, wd = rot @ twist[:3], rot @ twist[3:], rot @ accel[:3], rot @ accel[3:]
    theta = euler_zyx(world_rotation, previous_euler)
    b_inv = b_matrix_inverse(theta, min_cos_theta)
    theta_dot = b_inv @ w
    theta_ddot = euler_acceleration(theta, theta_dot, b_inv, wd)
    return (np.concatenate([world_position, theta]), np.concatenate([v, theta_dot]), np.concatenate([a, theta_ddot]))


def pose_error(reference: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """X_e = X_ref - X (4.21) with the Euler-angle components wrapped to (-π, π]."""
    err = np.asarray(reference, dtype=float) - pose
    e3, e4, e5 = err[3:].tolist()
    err[3:] = wrap_angle(e3), wrap_angle(e4), wrap_angle(e5)
    return err


def inverse_dynamics_torque(terms: ArmTerms, state: TaskState, u: np.ndarray, damping: float) -> np.ndarray:
    """τ = C q̇ + g + M J_a^-1 (u - J̇_a q̇): task-space inverse dynamics (4.13 without J^T u_f; damped J_a^-1).

    With it the arm obeys Ẍ = u (4.18) in free space. The thesis law (4.29) adds J^T F."""
    return terms.nonlinear + terms.mass_matrix @ damped_solve(state.analytical_jacobian, u - state.ja_dot_qdot, damping)


NULLSPACE_STIFFNESS = 25.0
"""Default k_n of the redundant arm's posture term [1/s²]: ω_n = 5 rad/s, a quarter of the task's position
bandwidth √K_pp = 20 rad/s (Table A.3), so the self-motion settles well apart from the task (≈1 s)."""
NULLSPACE_DAMPING = 10.0
"""Default d_n [1/s]: 2 √k_n, critically damped with :data:`NULLSPACE_STIFFNESS`."""


@dataclass(frozen=True)
class NullspaceGains:
    """Posture PD of a redundant arm's self-motion: q̈_0 = k_n (q_rest - q) - d_n q̇ (mass-scaled).

    ``rest_posture`` q_rest; None: the robot file's ``rest_posture``, or if it has none the configuration
    the arm was in at the controller's first step (the redundancy is held where it started). Choose one
    the task can reach close to: the posture term only acts in the null space, so a far rest keeps
    pulling the self-motion against the joint limits."""

    stiffness: float = NULLSPACE_STIFFNESS
    damping: float = NULLSPACE_DAMPING
    rest_posture: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (self.stiffness >= 0 and self.damping >= 0 and math.isfinite(self.stiffness + self.damping)):
            raise ValueError(f'nullspace gains must be finite and >= 0, got {self.stiffness}, {self.damping}')


def nullspace_torque(
    mass_matrix: np.ndarray,
    jacobian: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    rest_posture: np.ndarray,
    gains: NullspaceGains,
    damping: float = JACOBIAN_DAMPING,
) -> np.ndarray:
    """τ_n = (I - J^T J̄^T) τ_0,  τ_0 = M (k_n (q_rest - q) - d_n q̇),  J̄ = M^-1 J^T (J M^-1 J^T)^-1.

    The dynamically consistent null-space projection (Khatib): J M^-1 τ_n = 0, so τ_n changes no task
    acceleration and the hybrid law's task error is that of a 6-DOF arm; it only steers the
    redundancy toward ``rest_posture``. ``damping`` (γ) regularises J M^-1 J^T near a singularity.
    For n = 6 the null space is empty and τ_n = 0 (callers skip it).
    """
    tau0 = mass_matrix @ (gains.stiffness * (rest_posture - q) - gains.damping * qd)
    minv_jt = np.linalg.solve(mass_matrix, jacobian.T)  # M^-1 J^T (n x 6)
    inverse_inertia = jacobian @ minv_jt  # Λ^-1 = J M^-1 J^T
    if damping > 0.0:
        inverse_inertia = inverse_inertia + damping * _EYE6
    jbar_t_tau0 = np.linalg.solve(inverse_inertia, minv_jt.T @ tau0)  # J̄^T τ_0 = Λ J M^-1 τ_0
    return tau0 - jacobian.T @ jbar_t_tau0


class BaseFrameTrajectory:
    """A trajectory X_d(t) given in the follower's world, sampled in a leader's base frame.

    The leader's controller tracks X_d in its own base; ``transform`` maps leader-base coordinates into
    the world (``leader.transform``): p_b = R^T (p - t), R_b = R^T R(Θ), ω_b = R^T ω, ω̇_b = R^T ω̇ with
    ω = B(Θ) Θ̇ and ω̇ = B Θ̈ + Ḃ Θ̇ (4.5), and the Euler rates re-derived in the base (4.6).
    """

    def __init__(self, trajectory: Any, transform: RigidTransform) -> None:
        self.trajectory = trajectory
        self.transform = transform
        self._euler: np.ndarray | None = None

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pose, vel, acc = self.trajectory.sample(t)
        if self.transform.is_identity:
            return pose, vel, acc
        rot_t, trans = self.transform.rotation.T, self.transform.translation
        theta, theta_dot, theta_ddot = pose[3:], vel[3:], acc[3:]
        omega = b_matrix(theta) @ theta_dot
        omega_dot = b_matrix(theta) @ theta_ddot + np.array(_b_dot_times(theta, theta_dot))
        theta_b = euler_zyx(rot_t @ rotation_zyx(theta), self._euler)
        self._euler = theta_b
        b_inv = b_matrix_inverse(theta_b)
        theta_dot_b = b_inv @ (rot_t @ omega)
        theta_ddot_b = euler_acceleration(theta_b, theta_dot_b, b_inv, rot_t @ omega_dot)
        return (
            np.concatenate([rot_t @ (pose[:3] - trans), theta_b]),
            np.concatenate([rot_t @ vel[:3], theta_dot_b]),
            np.concatenate([rot_t @ acc[:3], theta_ddot_b]),
        )


def nullspace_from_dict(data: object, key: str) -> NullspaceGains:
    """``nullspace: {stiffness: k_n [1/s²], damping: d_n [1/s], rest_posture: [q...]}`` (follower and leader)."""
    data = as_mapping(data, key)
    check_keys(data, key, set(), {'stiffness', 'damping', 'rest_posture'})
    rest = data.get('rest_posture')
    return NullspaceGains(
        as_positive(data.get('stiffness', NULLSPACE_STIFFNESS), f'{key}.stiffness', allow_zero=True),
        as_positive(data.get('damping', NULLSPACE_DAMPING), f'{key}.damping', allow_zero=True),
        None if rest is None else as_vector(rest, f'{key}.rest_posture', None),
    )


class NullspacePosture:
    """The posture term of one redundant arm's controller: :func:`nullspace_torque` toward q_rest.

    q_rest is the gains' ``rest_posture``, else the robot file's, else the configuration of the first
    step (latched; :meth:`reset` forgets it). ``key`` names the config section in the length error."""

    def __init__(self, gains: NullspaceGains, robot_rest: np.ndarray | None, n_joints: int, damping: float, key: str):
        rest = gains.rest_posture
        if rest is not None and len(rest) != n_joints:
            raise ConfigError(f'{key}.rest_posture: expected {n_joints} entries (one per joint), got {len(rest)}')
        self.gains, self.damping = gains, damping
        self._configured = rest if rest is not None else robot_rest
        self.rest = self._configured

    def reset(self) -> None:
        self.rest = self._configured

    def torque(self, mass_matrix: np.ndarray, jacobian: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self.rest is None:
            self.rest = np.array(q, dtype=float)  # hold the redundancy where the arm started
        return nullspace_torque(mass_matrix, jacobian, q, qd, self.rest, self.gains, self.damping)
