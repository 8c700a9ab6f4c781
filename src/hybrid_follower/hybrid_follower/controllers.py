"""The control laws the thesis's hybrid controller is compared with, and the factory that builds any law.

Every law here has the :class:`~hybrid_follower.hybrid.HybridController` interface:
``compute(q, qd, leader, wrench, force_desired, wrench_frame='world'|'sensor') -> HybridOutput``, plus
``reset()`` (clears integrators, compliant references and the Euler-angle continuity). They all take
the leader's *measured* motion X_l, Ẋ_l, Ẍ_l as the position reference (synchronization) and F, the
wrench the flange applies to the environment in the world (= constraint) frame. Notation:
X_e = X_l - X, Ẋ_e = Ẋ_l - Ẋ, F_e = F_d - F, S_f from ``follower.selection_force``, S_p = I - S_f,
ID(u) = C q̇ + g + M J_a^-1 (u - J̇_a q̇) (task-space inverse dynamics, damped J_a^-1).

=================  ==================================================================================
``hybrid_thesis``   the thesis's law (4.29-4.32), :class:`HybridController`
``position``        the thesis's pure position mode, :class:`HybridController`
``raibert_craig``   Raibert & Craig 1981, kinematic hybrid control (:class:`RaibertCraigController`)
``yoshikawa``       Yoshikawa 1987, dynamic hybrid control, constant constraint (:class:`YoshikawaController`)
``parallel``        Chiaverini & Sciavicco 1993, parallel force/position (:class:`ParallelController`)
``impedance``       Hogan 1985, task-space impedance with force measurement (:class:`ImpedanceController`)
``admittance``      admittance (position-based impedance) as ros2_controllers' admittance_controller
                    (:class:`AdmittanceController`)
=================  ==================================================================================

Gains come from ``config/controllers.yaml`` (one section per law, tuned once by the rule stated
there and in :func:`hybrid_follower.controller_params.tuning_rule`), optionally overridden per scenario
by ``follower.controller_params`` (:mod:`hybrid_follower.controller_params`).
Integrator states are bounded (clamped: anti-windup) and only integrate on a force axis while the
measured force on it exceeds ``integrate_above_N`` (no wind-up during the free-space approach).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.ik import UnreachablePoseError, solve_ik
from arm_sim.model import ArmModel
from arm_sim.task_space import (
    damped_solve,
    inverse_dynamics_torque,
    pose_error,
    task_state,
)
from hybrid_common.config import ConfigError

from hybrid_follower.controller_params import controller_parameters
from hybrid_follower.hybrid import (
    ALL_CONTROLLERS,
    CONTROLLERS,
    HybridConfig,
    HybridController,
    HybridOutput,
    LeaderMotion,
)
from hybrid_follower.robust_law import RobustHybridController
from hybrid_follower.thesis_law import force_error, velocity_error, world_force

DEFAULT_PERIOD = 0.01  # s; DESIGN section 8 (100 Hz). Pass the scenario's control_period_s.


def make_controller(
    model: ArmModel,
    follower_spec_or_config: Any,
    *,
    period: float | None = None,
    controllers_file: str | Path | None = None,
):
    """Build the follower law named by ``controller``.

    ``follower_spec_or_config``: a :class:`HybridConfig`, a ``FollowerSpec`` (its ``.control``) or a
    ``Scenario`` (its ``.follower.control``; the period then defaults to its ``control_period``).
    ``model`` is the *controller's* model (it may differ from the plant's: model-mismatch studies).
    ``period`` [s] is the control period the integrators use (default: the scenario's, else 10 ms).
    ``hybrid_thesis`` and ``position`` return the unchanged :class:`HybridController`.
    """
    obj = follower_spec_or_config
    if hasattr(obj, 'follower') and hasattr(obj, 'control_period'):  # a Scenario
        period = obj.control_period if period is None else period
        obj = obj.follower
    config = obj.control if hasattr(obj, 'control') else obj
    if not isinstance(config, HybridConfig):
        raise TypeError(f'make_controller: expected a HybridConfig, FollowerSpec or Scenario, got {type(obj).__name__}')
    period = DEFAULT_PERIOD if period is None else float(period)
    if not period > 0:
        raise ConfigError(f'control period: expected a positive number of seconds, got {period}')
    if config.controller in CONTROLLERS:
        controller_parameters(config, controllers_file)  # rejects stray controller_params
        return HybridController(model, config)
    cls = LAWS[config.controller]
    return cls(model, config, controller_parameters(config, controllers_file), period)


# --- building blocks ------------------------------------------------------------------------------
class BoundedIntegrator:
    """z_{k+1} = clip(z_k + T e_k) per axis on ``axes``, with |gain_i z_i| <= limit (anti-windup clamp).

    An axis integrates only while the measured force on it exceeds ``threshold`` in magnitude (the
    force error is meaningless before contact; integrating it would wind the state up on the approach).
    """

    def __init__(self, axes: np.ndarray, gain: np.ndarray, limit: float, period: float, threshold: float) -> None:
        self.axes = np.asarray(axes, dtype=bool) & (np.asarray(gain) > 0)
        self.gain = np.asarray(gain, dtype=float)
        self.bound = np.where(self.axes, limit / np.where(self.gain > 0, self.gain, 1.0), 0.0)
        self.period = period
        self.threshold = threshold
        self.state = np.zeros(6)

    def reset(self) -> None:
        self.state = np.zeros(6)

    def update(self, error: np.ndarray, force: np.ndarray) -> np.ndarray:
        active = self.axes & (np.abs(force) > self.threshold)
        self.state = np.clip(self.state + np.where(active, self.period * error, 0.0), -self.bound, self.bound)
        return self.state

    @property
    def saturated(self) -> bool:
        return bool(np.any(self.axes & (np.abs(self.state) >= self.bound)))


class _TaskLaw:
    """Common measurement handling: model terms, X, Ẋ with Euler continuity, F in the world frame."""

    name = ''

    def __init__(self, model: ArmModel, config: HybridConfig, params: dict[str, Any], period: float) -> None:
        self.model = model
        self.data = model.new_data()
        self.config = config
        self.params = params
        self.period = period
        self._s_f = np.asarray(config.effective_selection_force, dtype=float)
        self._s_p = 1.0 - self._s_f
        self._euler: np.ndarray | None = None

    @property
    def previous_euler(self) -> np.ndarray | None:
        """Θ of the last step (the reference for Euler-angle continuity); None before the first."""
        return self._euler

    @previous_euler.setter
    def previous_euler(self, value) -> None:
        self._euler = None if value is None else np.asarray(value, dtype=float)

    def reset(self) -> None:
        """Forget all internal state (integrators, compliant reference, Euler continuity)."""
        self._euler = None

    def _measure(self, q, qd, wrench, wrench_frame):
        terms = self.model.terms(self.data, q, qd)
        force = world_force(wrench, terms.rotation, wrench_frame)
        state = task_state(terms, qd, self._euler, self.config.min_cos_theta)
        self._euler = state.pose[3:]
        return terms, state, force

    def _errors(self, q, qd, leader: LeaderMotion, wrench, force_desired, wrench_frame):
        """Measurements plus the thesis's errors X_e (4.21), Ẋ_e (4.23), F_e (4.22)."""
        terms, state, force = self._measure(q, qd, wrench, wrench_frame)
        return (
            terms,
            state,
            force,
            pose_error(leader.pose, state.pose),
            velocity_error(leader.velocity, state.velocity),
            force_error(force_desired, force),
        )

    def _id(self, terms, state, u):
        return inverse_dynamics_torque(terms, state, u, self.config.jacobian_damping)


class _IntegralLaw(_TaskLaw):
    """A law with one bounded integrator of F_e on the S_f axes (gain and bound named by the class)."""

    integral_gain = ''
    integral_limit = ''

    def __init__(self, model: ArmModel, config: HybridConfig, params: dict[str, Any], period: float) -> None:
        super().__init__(model, config, params, period)
        self.integrator = BoundedIntegrator(
            self.force_axes,
            params[self.integral_gain],
            params[self.integral_limit],
            period,
            params['integrate_above_N'],
        )

    @property
    def force_axes(self) -> np.ndarray:
        """The axes the force loop acts on (1) and leaves alone (0): S_f unless a law says otherwise."""
        return self._s_f

    def reset(self) -> None:
        super().reset()
        self.integrator.reset()


# --- the laws -------------------------------------------------------------------------------------
class RaibertCraigController(_IntegralLaw):
    """Raibert & Craig (1981), hybrid position/force control (thesis 3.2.2, eqs. 3.5-3.11).

    Errors are selected in the constraint frame (= world here) and mapped to the joints, position by
    J^-1 (3.6, 3.7), force by J^T (3.8); gravity compensation only, no inverse dynamics, no
    Coriolis or acceleration feed-forward (a kinematic scheme):

        q_e  = J_a^-1 S_p (K_pp X_e + K_pd Ẋ_e)                     (joint-space PD on J^-1-mapped errors)
        τ_p  = M_c q_e + g(q),   M_c = M(q_c), constant (gain matrix fixed at the tuning pose X_c)
        τ_f  = J^T S_f (F_d + K_fP F_e + K_fI ∫F_e - D_f Ẋ)         (feed-forward + PI force loop + damping)
        τ    = τ_p + τ_f                                             (3.9)

    The joint gain matrices are M_c·(task gains): near X_c the position axes get the Table A.3 dynamics.
    """

    name = 'raibert_craig'
    integral_gain, integral_limit = 'K_fI', 'force_integral_limit_N'

    def __init__(self, model, config, params, period) -> None:
        super().__init__(model, config, params, period)
        try:
            q_c = solve_ik(model, params['gain_pose'], params['gain_pose_guess'])
        except UnreachablePoseError as exc:
            raise ConfigError(f'controllers.raibert_craig.gain_pose: {exc}') from None
        self.gain_configuration = q_c
        self.gain_matrix = model.terms(model.new_data(), q_c, np.zeros_like(q_c)).mass_matrix  # M_c

    def compute(self, q, qd, leader: LeaderMotion, wrench, force_desired, wrench_frame: str = 'world') -> HybridOutput:
        p = self.params
        terms, state, force, x_e, xd_e, f_e = self._errors(q, qd, leader, wrench, force_desired, wrench_frame)
        u = self._s_p * (p['K_pp'] * x_e + p['K_pd'] * xd_e)
        q_e = damped_solve(state.analytical_jacobian, u, self.config.jacobian_damping)  # 3.6-3.7
        z = self.integrator.update(f_e, force)
        f_cmd = self._s_f * (force_desired + p['K_fP'] * f_e + p['K_fI'] * z - p['D_f'] * state.velocity)
        tau = self.gain_matrix @ q_e + terms.gravity + terms.jacobian.T @ f_cmd  # 3.8-3.9
        return HybridOutput(tau, state.pose, state.velocity, x_e, xd_e, f_e, u, force)


class YoshikawaController(_IntegralLaw):
    """Yoshikawa (1987), dynamic hybrid control, in the thesis's simplified constant-constraint form (3.2.3).

    Constraint frame E = I (constant, = world), E_F = rows of S_f, E_P = rows of S_p, Ė_F = 0, with
    the position and force feedback of Fig. 3.6:

        r̈_EPd = Ẍ_l + K_pd Ẋ_e + K_pp X_e                          (position feedback on E_P)
        a      = S_p r̈_EPd - S_f K_fd Ẋ                             (3.21's -Ė_F ṙ = 0, plus normal damping)
        τ_P    = M J_a^-1 (a - J̇_a q̇) + C q̇ + g                    (3.19, 3.21)
        τ_F    = J^T S_f (F_d + K_fP F_e + K_fI ∫F_e)                (3.20 with force feedback)
        τ      = τ_P + τ_F                                           (3.18)

    Unlike the thesis's law the measured force is not fed forward: force errors reach the position
    axes through W = J_a M^-1 J^T during transients. The normal damping replaces the rigid-constraint
    assumption (the wall is compliant), without it the approach would be undamped.
    """

    name = 'yoshikawa'
    integral_gain, integral_limit = 'K_fI', 'force_integral_limit_N'

    def compute(self, q, qd, leader: LeaderMotion, wrench, force_desired, wrench_frame: str = 'world') -> HybridOutput:
        p = self.params
        terms, state, force, x_e, xd_e, f_e = self._errors(q, qd, leader, wrench, force_desired, wrench_frame)
        r_epd = leader.acceleration + p['K_pd'] * xd_e + p['K_pp'] * x_e
        u = self._s_p * r_epd - self._s_f * p['K_fd'] * state.velocity
        z = self.integrator.update(f_e, force)
        f_cmd = self._s_f * (force_desired + p['K_fP'] * f_e + p['K_fI'] * z)
        tau = self._id(terms, state, u) + terms.jacobian.T @ f_cmd
        return HybridOutput(tau, state.pose, state.velocity, x_e, xd_e, f_e, u, force)


class ParallelController(_IntegralLaw):
    """Chiaverini & Sciavicco (1993), parallel force/position control, task-space inverse dynamics.

    The position loop acts on *all* axes (no S_p); a PI force loop shifts its reference along the
    force axes A, and its integral action makes the force loop dominate there in steady state:

        x_F = A (C_P F_e + C_I ∫F_e)                       (|x_F| bounded: anti-windup)
        u   = Ẍ_l + K_D Ẋ_e + K_P (X_e + x_F)
        τ   = ID(u) + J^T F

    ``force_axes`` sets A. The textbook form (``[1, 1, 1, 1, 1, 1]``, the default) has no selection
    matrix: the PI acts on the whole force vector (where C_P, C_I are non-zero: the three forces), so
    with F_d = 0 on the tangential axes a tangential contact force (friction) is regulated to zero
    too, by shifting the tangential reference (up to the bound). ``selection_force`` gives A = S_f,
    the selected variant (the comparison's ``parallel_selected``): the tangential axes are pure
    position control. At equilibrium in contact F = F_d on A exactly whatever the wall position
    (the integral takes up the offset); on the other axes the position converges to the leader.
    """

    name = 'parallel'
    integral_gain, integral_limit = 'C_I', 'position_offset_limit_m'

    @property
    def force_axes(self) -> np.ndarray:
        """A: every axis (textbook) or S_f (``force_axes: selection_force``)."""
        axes = self.params['force_axes']
        return self._s_f if isinstance(axes, str) else np.asarray(axes, dtype=float)

    def compute(self, q, qd, leader: LeaderMotion, wrench, force_desired, wrench_frame: str = 'world') -> HybridOutput:
        p = self.params
        terms, state, force, x_e, xd_e, f_e = self._errors(q, qd, leader, wrench, force_desired, wrench_frame)
        z = self.integrator.update(f_e, force)
        x_f = self.force_axes * (p['C_P'] * f_e + p['C_I'] * z)
        u = leader.acceleration + p['K_D'] * xd_e + p['K_P'] * (x_e + x_f)
        tau = self._id(terms, state, u) + terms.jacobian.T @ force
        return HybridOutput(tau, state.pose, state.velocity, x_e, xd_e, f_e, u, force)


class ImpedanceController(_TaskLaw):
    """Hogan (1985), impedance control in task space with force measurement and inverse dynamics.

    Target impedance between the reference X_r and the follower (all six axes, diagonal M_d, D_d, K_d):

        X_r = X_l + F_d / K_d                          (reference offset along the force axes by F_d/K_d,
                                                        the users' practice; none with force_reference: false)
        M_d Ë_r + D_d Ė_r + K_d (X_r - X) = F
        u = Ẍ_l + M_d^-1 (D_d Ẋ_e + K_d X_e + F_d - F)  (K_d (X_r - X) = K_d X_e + F_d: the offset is the F_d term)
        τ = ID(u) + J^T F                              (the measured force is cancelled, then re-shaped)

    There is no force loop: in steady state F = K_d (y_r - y) = F_d + K_d (y_l - y), so against a wall
    of stiffness k at y_w the force settles at k K_d/(k + K_d) · (y_r - y_w) = k/(k + K_d) · (F_d +
    K_d (y_l - y_w)): the offset reference's penetration through the two springs in series (F_d·k/(k + K_d)
    with the leader on the wall plane).
    """

    name = 'impedance'

    def compute(self, q, qd, leader: LeaderMotion, wrench, force_desired, wrench_frame: str = 'world') -> HybridOutput:
        p = self.params
        terms, state, force, x_e, xd_e, f_e = self._errors(q, qd, leader, wrench, force_desired, wrench_frame)
        h = f_e if p['force_reference'] else -force
        u = leader.acceleration + (p['D_d'] * xd_e + p['K_d'] * x_e + h) / p['M_d']
        tau = self._id(terms, state, u) + terms.jacobian.T @ force
        return HybridOutput(tau, state.pose, state.velocity, x_e, xd_e, f_e, u, force)


class AdmittanceController(_TaskLaw):
    """Admittance control (position-based impedance), as ros2_controllers' ``admittance_controller``.

    An outer mass-spring-damper driven by the F/T reading moves a compliant offset Δ of the reference
    on the selected axes A (default S_f); an inner position loop tracks X_c = X_l + Δ:

        M_a Δ̈ + D_a Δ̇ + K_a Δ = A (F_d - F)           (Δ̈ held over the control period, as the plant's
                                                         torque; |Δ| <= offset_limit_m, Δ̇ = 0 at the bound;
                                                         F_d enters as the reference offset F_d/K_a)

    ``inner_loop: joint_pd`` (default) is the robot's own position servo, as under ros2_controllers'
    admittance_controller (which writes joint position/velocity references through a differential IK):

        q̇_c = J_a^-1(q_c) (Ẋ_c + λ (X_c - X(q_c)))     (closed-loop differential IK, q_c += T q̇_c)
        q̈_c = J_a^-1(q_c) Ẍ_c,  Ẍ_c = Ẍ_l + Δ̈
        τ   = M_c (q̈_c + ω² (q_c - q) + 2 ζ ω (q̇_c - q̇)) + g(q)

    a joint PD with the reference's acceleration fed forward through a constant gain matrix
    M_c = M(q at the gain pose) and gravity compensation: no configuration-dependent inertia, no
    Coriolis terms, no J^T F (the contact force is a disturbance the servo's stiffness resists). Near
    the gain pose every joint loop has the bandwidth ω. Without the Δ̈ feed-forward the admittance
    (53 rad/s contact bandwidth by the tuning rule) would be faster than this 20 rad/s servo and
    bounce on every wall (linear check: spectral radius 1.04 at the tuning point). ``inner_loop: ideal`` is
    the previous idealisation, the thesis's position loop through inverse dynamics
    (u = Ẍ_l + Δ̈ + K_pd (Ẋ_l + Δ̇ - Ẋ) + K_pp (X_l + Δ - X), τ = ID(u) + J^T F), which makes the law
    the impedance law in another form.

    Steady state (ideal inner loop): K_a Δ = F_d - F, i.e. F = F_d + K_a (y_l - y) on a selected axis,
    and against a wall of stiffness k at y_w: F = k/(k + K_a) · (F_d + K_a (y_l - y_w)). The joint PD
    adds its own compliance c = w / ω² in series (y = y_c - c F, w the mobility along the axis).
    K_a = 0 gives pure force regulation (F -> F_d).
    """

    name = 'admittance'

    def __init__(self, model, config, params, period) -> None:
        super().__init__(model, config, params, period)
        axes = params['selected_axes']
        self.axes = self._s_f.copy() if isinstance(axes, str) else np.asarray(axes, dtype=float)
        self.offset = np.zeros(6)
        self.offset_velocity = np.zeros(6)
        self.command_q: np.ndarray | None = None  # q_c of the joint servo (None: not started)
        self._command_euler: np.ndarray | None = None
        self._command_data = model.new_data()
        if params['inner_loop'] == 'joint_pd':
            try:
                q_g = solve_ik(model, params['gain_pose'], params['gain_pose_guess'])
            except UnreachablePoseError as exc:
                raise ConfigError(f'controllers.admittance.gain_pose: {exc}') from None
            m_c = model.terms(model.new_data(), q_g, np.zeros_like(q_g)).mass_matrix
            omega, zeta = params['inner_omega'], params['inner_zeta']
            self.joint_inertia = m_c  # M_c
            self.joint_stiffness = omega * omega * m_c  # M_c ω²
            self.joint_damping = 2.0 * zeta * omega * m_c  # M_c 2 ζ ω

    def reset(self) -> None:
        super().reset()
        self.offset = np.zeros(6)
        self.offset_velocity = np.zeros(6)
        self.command_q = None
        self._command_euler = None

    def _offset_reference(self, f_e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Δ_k, Δ̇_k, Δ̈_k) for this step; then advances the filter to k+1 exactly as the plant moves
        under a held acceleration (Δ += T Δ̇ + T²/2 Δ̈, Δ̇ += T Δ̈), so a perfectly tracking inner loop
        sees no error from the discretisation."""
        p, dt = self.params, self.period
        off, vel = self.offset, self.offset_velocity
        acc = self.axes * (f_e - p['D_a'] * vel - p['K_a'] * off) / p['M_a']
        new_off = off + dt * vel + 0.5 * dt * dt * acc
        new_vel = vel + dt * acc
        limit = p['offset_limit_m']
        clipped = np.abs(new_off) > limit
        self.offset = np.clip(new_off, -limit, limit)
        self.offset_velocity = np.where(clipped, 0.0, new_vel)
        return off, vel, acc

    def _joint_reference(
        self, q: np.ndarray, pose: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_c, q̇_c, q̈_c) of this step from the closed-loop differential IK of X_c (q̈_c = J_a^-1 Ẍ_c, no
        J̇_a term, as admittance_controller's joint accelerations); advances q_c to k+1. q_c starts at
        the measured q (the servo holds where the robot is when the law starts)."""
        q_c = q.copy() if self.command_q is None else self.command_q
        zero = np.zeros_like(q_c)
        state = task_state(
            self.model.terms(self._command_data, q_c, zero), zero, self._command_euler, self.config.min_cos_theta
        )
        self._command_euler = state.pose[3:]
        damping = self.config.jacobian_damping
        rhs = velocity + self.params['ik_gain'] * pose_error(pose, state.pose)
        qd_c = damped_solve(state.analytical_jacobian, rhs, damping)
        qdd_c = damped_solve(state.analytical_jacobian, acceleration, damping)
        self.command_q = q_c + self.period * qd_c
        return q_c, qd_c, qdd_c

    def compute(self, q, qd, leader: LeaderMotion, wrench, force_desired, wrench_frame: str = 'world') -> HybridOutput:
        p = self.params
        terms, state, force, x_e, xd_e, f_e = self._errors(q, qd, leader, wrench, force_desired, wrench_frame)
        off, vel, acc = self._offset_reference(f_e)
        if p['inner_loop'] == 'ideal':
            u = leader.acceleration + acc + p['K_pd'] * (xd_e + vel) + p['K_pp'] * (x_e + off)
            tau = self._id(terms, state, u) + terms.jacobian.T @ force
        else:
            u = leader.acceleration + acc  # Ẍ_c, fed forward through J_a^-1 and M_c
            q_now = np.asarray(q, dtype=float)
            q_c, qd_c, qdd_c = self._joint_reference(q_now, leader.pose + off, leader.velocity + vel, u)
            servo = self.joint_stiffness @ (q_c - q) + self.joint_damping @ (qd_c - qd)
            tau = self.joint_inertia @ qdd_c + servo + terms.gravity
        return HybridOutput(tau, state.pose, state.velocity, x_e, xd_e, f_e, u, force)


LAWS = {
    c.name: c
    for c in (
        RaibertCraigController,
        YoshikawaController,
        ParallelController,
        ImpedanceController,
        AdmittanceController,
        RobustHybridController,
    )
}
assert set(LAWS) | set(CONTROLLERS) == set(ALL_CONTROLLERS)
