"""The thesis's hybrid force/motion synchronization law (chapter 4, eq. 4.21-4.32), equation by equation.

Read it side by side with the thesis: one function per equation, every matrix formed, composed by
:func:`hybrid_law` in the order of 4.29-4.32. Diagonal matrices (S_p, S_f, K_pp, K_pd, K_fp, K_fd)
are held as their diagonals, so K v is written ``K * v``. The task-space quantities are the array
forms of :mod:`arm_sim.euler` and :mod:`arm_sim.task_space` (shared with the leader's tracking law
and the comparison laws):

    ω     = B(Θ) Θ̇,  B^-1(Θ)                           4.5, 4.6   arm_sim.euler.b_matrix, b_matrix_inverse
    X     = [p; Θ]                                      4.8        arm_sim.task_space.task_pose
    J_a   = diag(I, B^-1) J                             4.11       arm_sim.task_space.analytical_jacobian
    Ẋ     = J_a q̇,  Ẍ = J_a q̈ + J̇_a q̇                  4.9, 4.10  arm_sim.task_space.task_state
    W     = J_a M^-1 J^T                                4.17       arm_sim.task_space.mobility_tensor
    X_e   = X_l - X  (Euler angles wrapped to (-π, π])  4.21       arm_sim.task_space.pose_error
    F_e   = F_d - F                                     4.22       force_error
    Ẋ_e   = Ẋ_l - Ẋ                                     4.23       velocity_error
    τ     = C q̇ + g + M J_a^-1 (u - J̇_a q̇) + J^T F      4.29       joint_torque
    u     = S_p α_p + S_f α_f                           4.30       task_input
    α_p   = Ẍ_l + K_pd Ẋ_e + K_pp X_e                   4.31       alpha_p
    α_f   = W K_fp F_e - K_fd Ẋ                         4.32       alpha_f

J_a^-1 is the damped pseudo-inverse J_a^T (J_a J_a^T + γ I)^-1 of chapter 5. X_l, Ẋ_l, Ẍ_l are the
leader's measured motion (:func:`leader_motion`), F the measured wrench the flange applies to the
environment, world frame. Pure position mode (``controller: position``): S_p = I, S_f = 0 and F is
not fed forward.

This is not the production path. :class:`hybrid_follower.hybrid.HybridController` computes the same
law with fewer operations (see its docstring) and ``test/test_optimized_equivalence.py`` checks it
against this module to round-off; ``scripts/bench.py`` times both. :class:`ThesisLaw` and
:class:`ThesisLeaderObserver` give these functions the controller and observer interfaces, so a
headless simulation runs on them unchanged.
"""

from __future__ import annotations

import numpy as np
from arm_sim.euler import MIN_COS_THETA
from arm_sim.model import ArmModel, ArmTerms
from arm_sim.task_space import (
    NullspacePosture,
    TaskState,
    inverse_dynamics_torque,
    mobility_tensor,
    pose_error,
    task_state,
)
from hybrid_common.config import ConfigError
from wall_sensor.sensor import sensor_to_world

from hybrid_follower.hybrid import CONTROLLERS, HybridConfig, HybridOutput, LeaderMotion

_ZERO6 = np.zeros(6)


# --- the equations --------------------------------------------------------------------------------


def force_error(force_desired: np.ndarray, force: np.ndarray) -> np.ndarray:
    """F_e = F_d - F (4.22)."""
    return force_desired - force


def velocity_error(leader_velocity: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Ẋ_e = Ẋ_l - Ẋ (4.23)."""
    return leader_velocity - velocity


def alpha_p(xdd_l: np.ndarray, xd_e: np.ndarray, x_e: np.ndarray, k_pd: np.ndarray, k_pp: np.ndarray) -> np.ndarray:
    """α_p = Ẍ_l + K_pd Ẋ_e + K_pp X_e (4.31): PD on the errors plus the leader's acceleration fed forward."""
    return xdd_l + k_pd * xd_e + k_pp * x_e


def alpha_f(w: np.ndarray, f_e: np.ndarray, xd: np.ndarray, k_fp: np.ndarray, k_fd: np.ndarray) -> np.ndarray:
    """α_f = W K_fp F_e - K_fd Ẋ (4.32): the force error mapped through the mobility tensor W, plus damping."""
    return w @ (k_fp * f_e) - k_fd * xd


def task_input(s_p: np.ndarray, a_p: np.ndarray, s_f: np.ndarray, a_f: np.ndarray) -> np.ndarray:
    """u = S_p α_p + S_f α_f (4.30): α_p on the position-controlled axes, α_f on the force-controlled ones."""
    return s_p * a_p + s_f * a_f


def joint_torque(terms: ArmTerms, state: TaskState, u: np.ndarray, force: np.ndarray, damping: float) -> np.ndarray:
    """τ = C q̇ + g + M J_a^-1 (u - J̇_a q̇) + J^T F (4.29): task-space inverse dynamics (Ẍ = u, 4.18)
    with the measured force fed forward (4.13 with u_f = F)."""
    return inverse_dynamics_torque(terms, state, u, damping) + terms.jacobian.T @ force


# --- the law --------------------------------------------------------------------------------------


def hybrid_law(
    terms: ArmTerms,
    qd: np.ndarray,
    leader: LeaderMotion,
    force: np.ndarray,
    force_desired: np.ndarray,
    config: HybridConfig,
    previous_euler: np.ndarray | None = None,
) -> HybridOutput:
    """τ of 4.29-4.32 at one measured state.

    ``terms`` are the model terms at (q, q̇), ``force`` is F (world frame), ``previous_euler`` the Θ
    of the previous step (Euler-angle continuity). Raises :class:`arm_sim.euler.EulerSingularityError`
    when |cos θ| < ``config.min_cos_theta``.
    """
    g = config.gains
    s_p, s_f = config.selection_position, config.effective_selection_force  # 4.20, 4.19
    state = task_state(terms, qd, previous_euler, config.min_cos_theta)  # X, Ẋ, J_a, J̇_a q̇ (4.8-4.11)
    x_e = pose_error(leader.pose, state.pose)  # 4.21
    f_e = force_error(force_desired, force)  # 4.22
    xd_e = velocity_error(leader.velocity, state.velocity)  # 4.23
    w = mobility_tensor(state.analytical_jacobian, terms.mass_matrix, terms.jacobian)  # 4.17
    u = task_input(
        s_p,
        alpha_p(leader.acceleration, xd_e, x_e, g.K_pd, g.K_pp),  # 4.30, 4.31
        s_f,
        alpha_f(w, f_e, state.velocity, g.K_fp, g.K_fd),
    )  # 4.32
    fed_forward = _ZERO6 if config.controller == 'position' else force  # pure position mode ignores F
    tau = joint_torque(terms, state, u, fed_forward, config.jacobian_damping)  # 4.29
    return HybridOutput(tau, state.pose, state.velocity, x_e, xd_e, f_e, u, force, mobility=w)


def leader_motion(
    terms: ArmTerms,
    qd: np.ndarray,
    qdd: np.ndarray,
    previous_euler: np.ndarray | None = None,
    min_cos_theta: float = MIN_COS_THETA,
) -> LeaderMotion:
    """X_l, Ẋ_l = J_a q̇_l, Ẍ_l = J_a q̈_l + J̇_a q̇_l (4.8-4.10) from the leader's measured joint state
    (``terms`` at (q_l, q̇_l); leader base = world frame)."""
    state = task_state(terms, qd, previous_euler, min_cos_theta)
    return LeaderMotion(state.pose, state.velocity, state.analytical_jacobian @ qdd + state.ja_dot_qdot)


def world_force(wrench: np.ndarray, rotation: np.ndarray, wrench_frame: str = 'world') -> np.ndarray:
    """F in the world frame from ``wrench`` given in ``wrench_frame``: 'world' (F itself) or 'sensor'
    (the wrist sensor's reading, flange frame: F = -[R f_s; R m_s] with R the flange orientation)."""
    if wrench_frame == 'sensor':
        return sensor_to_world(wrench, rotation)
    if wrench_frame == 'world':
        return np.asarray(wrench, dtype=float)
    raise ValueError(f"wrench_frame: expected 'world' or 'sensor', got {wrench_frame!r}")


# --- the controller and observer interfaces -------------------------------------------------------


class ThesisLaw:
    """:func:`hybrid_law` with the :class:`hybrid_follower.hybrid.HybridController` interface."""

    def __init__(self, model: ArmModel, config: HybridConfig) -> None:
        if config.controller not in CONTROLLERS:
            raise ConfigError(
                f'follower.controller: {config.controller!r} is not the thesis law; expected one of {list(CONTROLLERS)}'
            )
        self.model = model
        self.data = model.new_data()
        self.config = config
        self.previous_euler: np.ndarray | None = None  # Θ of the last step (Euler-angle continuity)
        self.posture = NullspacePosture(
            config.nullspace, model.rest_posture, model.n_joints, config.jacobian_damping, 'follower.nullspace'
        )

    def reset(self) -> None:
        """Forget the Euler continuity and a latched rest posture (the law has no other internal state)."""
        self.previous_euler = None
        self.posture.reset()

    def compute(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        leader: LeaderMotion,
        wrench: np.ndarray,
        force_desired: np.ndarray,
        wrench_frame: str = 'world',
    ) -> HybridOutput:
        """τ for the measured state; ``wrench`` in ``wrench_frame`` (see :func:`world_force`)."""
        terms = self.model.terms(self.data, q, qd)
        if wrench_frame == 'sensor':  # a sensor frame offset from the tool: the wrench about the tool point
            wrench = self.model.sensor_wrench_in_tool_frame(wrench)
        out = hybrid_law(
            terms,
            qd,
            leader,
            world_force(wrench, terms.rotation, wrench_frame),
            force_desired,
            self.config,
            self.previous_euler,
        )
        if self.model.n_joints > 6:  # redundant arm: + the null-space posture term (not in the thesis)
            out.torque = out.torque + self.posture.torque(terms.mass_matrix, terms.jacobian, q, qd)
        self.previous_euler = out.pose[3:]
        return out


class ThesisLeaderObserver:
    """:func:`leader_motion` with the :class:`hybrid_follower.hybrid.LeaderObserver` interface
    (identity leader-to-world transform)."""

    def __init__(self, model: ArmModel, min_cos_theta: float = MIN_COS_THETA) -> None:
        self.model = model
        self.data = model.new_data()
        self.min_cos_theta = min_cos_theta
        self.previous_euler: np.ndarray | None = None

    def motion(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> LeaderMotion:
        """X_l, Ẋ_l, Ẍ_l of the leader's joint state (q_l, q̇_l, q̈_l)."""
        out = leader_motion(self.model.terms(self.data, q, qd), qd, qdd, self.previous_euler, self.min_cos_theta)
        self.previous_euler = out.pose[3:]
        return out
