"""The follower's hybrid force/motion synchronization controller (thesis 4.29-4.32): the fast kernel.

    τ   = C q̇ + g + M J_a^-1 (u - J̇_a q̇) + J^T F          (4.29)
    u   = S_p α_p + S_f α_f                                   (4.30)
    α_p = Ẍ_l + K_pd Ẋ_e + K_pp X_e                          (4.31)
    α_f = W K_fp F_e - K_fd Ẋ,   W = J_a M^-1 J^T              (4.32, 4.17)

The law reads equation by equation in :mod:`hybrid_follower.thesis_law` (the readable form, one
function per equation, and the oracle of ``test/test_optimized_equivalence.py``). This module is the
production path of the same law, written for speed (:class:`HybridController`, :class:`LeaderObserver`),
with the configuration and the data types both forms share.

X_l is the leader's *measured* pose mapped into the follower's world frame. F is the measured wrench
the flange applies to the environment, world frame. J_a^-1 is the damped pseudo-inverse
J_a^T (J_a J_a^T + γ I)^-1 (thesis chapter 5). Pure position mode (``controller: position``) is the
thesis's: S_p = I, S_f = 0 and the force measurement is ignored entirely (no J^T F feed-forward).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import eigenpy
import numpy as np
import pinocchio as pin
from arm_sim.euler import (
    MIN_COS_THETA,
    b_inverse_entries,
    b_inverse_times,
    euler_acceleration_entries,
    euler_trig,
    euler_zyx_entries,
    wrap_angle,
)
from arm_sim.model import LWA, ArmModel
from arm_sim.task_space import (
    JACOBIAN_DAMPING,
    NullspaceGains,
    NullspacePosture,
    RigidTransform,
    leader_task_motion,
    nullspace_from_dict,
)
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys, choice

DEFAULT_CONTROLLER = 'hybrid_thesis'
"""``follower.controller`` when a scenario does not name one: the thesis's law."""
CONTROLLERS = (DEFAULT_CONTROLLER, 'position')
# Laws it is compared with (hybrid_follower.controllers; build any of them with make_controller()).
COMPARISON_CONTROLLERS = ('raibert_craig', 'yoshikawa', 'parallel', 'impedance', 'admittance')
# The extended law beyond the thesis (hybrid_follower.robust_law; built by make_controller() too).
EXTENDED_CONTROLLERS = ('hybrid_robust',)
ALL_CONTROLLERS = CONTROLLERS + COMPARISON_CONTROLLERS + EXTENDED_CONTROLLERS


@dataclass(frozen=True)
class HybridGains:
    """Table A.3 of the thesis by default."""

    K_pp: np.ndarray
    K_pd: np.ndarray
    K_fp: np.ndarray
    K_fd: np.ndarray

    @classmethod
    def from_dict(cls, data: object, key: str = 'follower.gains') -> HybridGains:
        data = as_mapping(data, key)
        check_keys(data, key, {'K_pp', 'K_pd', 'K_fp', 'K_fd'})
        return cls(*(as_vector(data[k], f'{key}.{k}', 6, positive=True) for k in ('K_pp', 'K_pd', 'K_fp', 'K_fd')))


@dataclass(frozen=True)
class HybridConfig:
    gains: HybridGains
    selection_force: np.ndarray  # diagonal of S_f (4.19): 1 = force-controlled axis
    controller: str = DEFAULT_CONTROLLER
    jacobian_damping: float = JACOBIAN_DAMPING  # γ of the damped pseudo-inverse
    min_cos_theta: float = MIN_COS_THETA  # Euler-representation guard (raise threshold)
    # Overrides of a comparison law's gains (merged over config/controllers.yaml); unused by HybridController.
    controller_params: dict[str, Any] | None = None
    nullspace: NullspaceGains = field(default_factory=NullspaceGains)  # redundant arms (n > 6) only

    def __post_init__(self) -> None:
        s = np.asarray(self.selection_force)
        if s.shape != (6,) or not np.all((s == 0) | (s == 1)):
            raise ConfigError(f'follower.selection_force: expected 6 entries each 0 or 1, got {s.tolist()}')
        if self.controller not in ALL_CONTROLLERS:
            raise ConfigError(f'follower.controller: expected one of {list(ALL_CONTROLLERS)}, got {self.controller!r}')

    @property
    def selection_position(self) -> np.ndarray:
        """Diagonal of S_p = I - S_f (4.20); all ones in pure position mode."""
        return np.ones(6) if self.controller == 'position' else 1.0 - self.effective_selection_force

    @property
    def effective_selection_force(self) -> np.ndarray:
        return np.zeros(6) if self.controller == 'position' else np.asarray(self.selection_force, dtype=float)

    @classmethod
    def from_dict(cls, data: object, key: str = 'follower') -> HybridConfig:
        data = as_mapping(data, key)
        s_f = as_vector(data.get('selection_force'), f'{key}.selection_force', 6)
        if 'selection_position' in data:
            s_p = as_vector(data['selection_position'], f'{key}.selection_position', 6)
            if not np.array_equal(s_p + s_f, np.ones(6)):
                raise ConfigError(
                    f'{key}.selection_position: S_p + S_f must equal I (4.20); '
                    f'got S_p={s_p.tolist()}, S_f={s_f.tolist()}'
                )
        params = data.get('controller_params')
        if params is not None:
            params = dict(as_mapping(params, f'{key}.controller_params'))
        return cls(
            HybridGains.from_dict(data.get('gains'), f'{key}.gains'),
            s_f,
            choice(data.get('controller', DEFAULT_CONTROLLER), f'{key}.controller', ALL_CONTROLLERS),
            as_positive(data.get('jacobian_damping', JACOBIAN_DAMPING), f'{key}.jacobian_damping', allow_zero=True),
            _min_cos_theta(data.get('min_cos_theta', MIN_COS_THETA), f'{key}.min_cos_theta'),
            params,
            nullspace_from_dict(data.get('nullspace', {}), f'{key}.nullspace'),
        )


def _min_cos_theta(value: Any, key: str) -> float:
    out = as_positive(value, key)
    if out >= 1.0:
        raise ConfigError(f'{key}: expected a number in (0, 1) (a bound on |cos θ|), got {out}')
    return out


@dataclass
class LeaderMotion:
    """X_l, Ẋ_l, Ẍ_l in the follower's world frame."""

    pose: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass
class HybridOutput:
    torque: np.ndarray
    pose: np.ndarray  # X
    velocity: np.ndarray  # Ẋ
    pose_error: np.ndarray  # X_e
    velocity_error: np.ndarray  # Ẋ_e
    force_error: np.ndarray  # F_e
    u: np.ndarray
    force: np.ndarray  # F used (world frame; the thesis's F)
    mobility: np.ndarray | None = field(default=None, repr=False)  # W if a law forms it (the thesis law only needs W v)


class LeaderObserver:
    """Turns the leader's measured joint state into X_l, Ẋ_l, Ẍ_l (keeps its own Euler continuity).

    One forward-kinematics pass (q, q̇, q̈) of the leader's model gives the flange pose, twist and
    classical acceleration J q̈ + J̇ q̇; the Euler-rate conversion (4.5-4.6) is scalar math
    (:func:`arm_sim.task_space.leader_task_motion` is the same computation on arrays, used when the
    leader base is not the world frame). The readable form, Ẍ_l = J_a q̈ + J̇_a q̇ from the full model
    terms, is :func:`hybrid_follower.thesis_law.leader_motion`.
    """

    def __init__(
        self, model: ArmModel, transform: RigidTransform | None = None, min_cos_theta: float = MIN_COS_THETA
    ) -> None:
        self.model = model
        self.data = model.new_data()
        self.transform = transform or RigidTransform.identity()
        self.min_cos_theta = min_cos_theta
        self._euler: np.ndarray | tuple[float, float, float] | None = None  # Θ of the last sample

    def motion(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> LeaderMotion:
        if not self.transform.is_identity:
            rotation, position, twist, accel = self.model.flange_motion(self.data, q, qd, qdd)
            pose, vel, acc = leader_task_motion(
                rotation, position, twist, accel, self.transform, self._euler, self.min_cos_theta
            )
            self._euler = pose[3:]
            return LeaderMotion(pose, vel, acc)
        model, data, fid = self.model.model, self.data, self.model.flange_frame_id
        pin.forwardKinematics(model, data, q, qd, qdd)
        (r00, _, _, x), (r10, _, _, y), (r20, r21, r22, z), _ = pin.updateFramePlacement(
            model, data, fid
        ).homogeneous.tolist()
        vx, vy, vz, w0, w1, w2 = pin.getFrameVelocity(model, data, fid, LWA).vector.tolist()
        ax, ay, az, a0, a1, a2 = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector.tolist()
        phi, theta, psi = euler_zyx_entries(r00, r10, r20, r21, r22, self._euler)
        cf, sf, ct, st, tt = euler_trig(phi, theta, self.min_cos_theta)
        dphi, dth, dpsi = b_inverse_times(cf, sf, ct, tt, w0, w1, w2)  # Θ̇ = B^-1 ω (4.5)
        ddphi, ddth, ddpsi = euler_acceleration_entries(cf, sf, ct, st, tt, dphi, dth, dpsi, a0, a1, a2)  # Θ̈
        self._euler = (phi, theta, psi)
        return LeaderMotion(
            np.array((x, y, z, phi, theta, psi)),
            np.array((vx, vy, vz, dphi, dth, dpsi)),
            np.array((ax, ay, az, ddphi, ddth, ddpsi)),
        )


def _world_wrench(wrench: np.ndarray, wrench_frame: str, placement: list[list[float]]) -> np.ndarray:
    """F in the world frame: ``wrench`` itself, or from the wrist sensor's reading F = -[R f_s; R m_s]
    (R from ``placement``, the flange's homogeneous transform as nested lists)."""
    if wrench_frame == 'sensor':
        (r00, r01, r02, _), (r10, r11, r12, _), (r20, r21, r22, _), _ = placement
        f0, f1, f2, m0, m1, m2 = wrench.tolist()
        return np.array(
            (
                -(r00 * f0 + r01 * f1 + r02 * f2),
                -(r10 * f0 + r11 * f1 + r12 * f2),
                -(r20 * f0 + r21 * f1 + r22 * f2),
                -(r00 * m0 + r01 * m1 + r02 * m2),
                -(r10 * m0 + r11 * m1 + r12 * m2),
                -(r20 * m0 + r21 * m1 + r22 * m2),
            )
        )
    if wrench_frame == 'world':
        return np.array(wrench, dtype=float)
    raise ValueError(f"wrench_frame: expected 'world' or 'sensor', got {wrench_frame!r}")


class HybridController:
    """Hybrid force/motion synchronization law of the thesis (see module docstring): the fast kernel.

    :meth:`compute` is :func:`hybrid_follower.thesis_law.hybrid_law` written for speed (it runs every
    10 ms on every follower): one ``computeAllTerms`` pass gives M, C q̇ + g, J and J̇ q̇ (the classical
    flange acceleration of that pass, which runs at q̈ = 0); W K_fp F_e is M^-1 through the Cholesky
    factor of that M, without forming W; the damped J_a^-1 is one LLT solve; M y + C q̇ + g is one
    RNEA pass; the Euler (3-vector) algebra is scalar (:mod:`arm_sim.euler`'s per-step core).
    ``test/test_optimized_equivalence.py`` checks it against the readable form, which forms every
    matrix of 4.17 and 4.29 (round-off agreement over whole scenarios).
    """

    def __init__(self, model: ArmModel, config: HybridConfig) -> None:
        if config.controller not in CONTROLLERS:
            # Fail loudly rather than run the thesis law under another law's name.
            raise ConfigError(
                f'follower.controller: {config.controller!r} is not a HybridController law; '
                'build it with hybrid_follower.controllers.make_controller()'
            )
        self.model = model
        self.data = model.new_data()
        self.config = config
        g = config.gains
        self._s_p = config.selection_position
        self._s_f = config.effective_selection_force
        self._use_force = config.controller != 'position'
        self._euler: tuple[float, ...] | None = None
        self._k_pp, self._k_pd, self._k_fp = g.K_pp, g.K_pd, g.K_fp
        self._k_fd_f = self._s_f * g.K_fd  # S_f K_fd
        self._damping = config.jacobian_damping
        self._damped_eye = config.jacobian_damping * np.eye(6)
        self._llt = eigenpy.LLT(6)  # reused factorization of J_a J_a^T + γ I
        self._euler_map = np.eye(6)
        self._euler_map[3, 5] = 1.0  # B^-1 row φ̇ = [cφ tθ, sφ tθ, 1]
        self._euler_map[4, 5] = self._euler_map[5, 5] = 0.0
        self._redundant = model.n_joints > 6  # null-space posture term (nullspace_torque)
        self._sensor_offset = model.sensor_in_tool is not None  # F/T sensor frame != tool frame
        self._posture = NullspacePosture(
            config.nullspace, model.rest_posture, model.n_joints, config.jacobian_damping, 'follower.nullspace'
        )
        if self._redundant:
            self._lower = np.tril_indices(model.n_joints, -1)

    @property
    def previous_euler(self) -> tuple[float, ...] | None:
        """Θ of the last step (the reference for Euler-angle continuity); None before the first."""
        return self._euler

    @previous_euler.setter
    def previous_euler(self, value: Sequence[float] | np.ndarray | None) -> None:
        self._euler = None if value is None else tuple(float(v) for v in value)

    def reset(self) -> None:
        """Forget the Euler continuity (and a latched null-space rest posture; the law has no other state)."""
        self._euler = None
        self._posture.reset()

    def compute(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        leader: LeaderMotion,
        wrench: np.ndarray,
        force_desired: np.ndarray,
        wrench_frame: str = 'world',
    ) -> HybridOutput:
        """τ for the measured state. ``wrench`` is F in the world frame, or with
        ``wrench_frame='sensor'`` the wrist sensor's reading (wrench on the sensor, flange frame).

        Where the operations differ from :func:`hybrid_follower.thesis_law.hybrid_law` (same law,
        round-off apart): J_a is diag(I, B^-1) J as one 6x6 product; W K_fp F_e is J_a (M^-1 (J^T K_fp F_e))
        without forming W; u is built in place (S_p, S_f are 0/1, so regrouping S_f (a - K_fd Ẋ) as
        S_f a - (S_f K_fd) Ẋ is exact) and pure position mode skips α_f and J^T F; τ is one RNEA pass
        M y + C q̇ + g with y = J_a^-1 (u - J̇_a q̇), then + J^T F. It is one function on purpose: each
        extra Python call costs about 0.3 µs against a budget of a few µs per term (``scripts/bench.py``).
        """
        model, data, fid = self.model.model, self.data, self.model.flange_frame_id
        pin.computeAllTerms(model, data, q, qd)
        jac = pin.getFrameJacobian(model, data, fid, LWA)
        placement = pin.updateFramePlacement(model, data, fid).homogeneous.tolist()
        (r00, _, _, px), (r10, _, _, py), (r20, r21, r22, pz), _ = placement
        b0, b1, b2, b3, b4, b5 = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector.tolist()  # J̇ q̇
        phi, theta, psi = euler_zyx_entries(r00, r10, r20, r21, r22, self._euler)
        cf, sf, ct, st, tt = euler_trig(phi, theta, self.config.min_cos_theta)
        t = self._euler_map  # diag(I, B^-1): J_a = diag(I, B^-1) J (4.11); constant entries set once
        t[3, 3], t[3, 4], t[4, 3], t[4, 4], t[5, 3], t[5, 4] = b_inverse_entries(cf, sf, ct, tt)
        ja = np.dot(t, jac)
        velocity = np.dot(ja, qd)  # Ẋ = J_a q̇ (4.9)
        _, _, _, dphi, dth, dpsi = velocity.tolist()
        e0, e1, e2 = euler_acceleration_entries(cf, sf, ct, st, tt, dphi, dth, dpsi, b3, b4, b5)
        ja_dot_qdot = np.array((b0, b1, b2, e0, e1, e2))  # J̇_a q̇ = [J̇_v q̇; B^-1 (J̇_ω q̇ - Ḃ Θ̇)] (4.10)
        l0, l1, l2, l3, l4, l5 = leader.pose.tolist()
        pose = np.array((px, py, pz, phi, theta, psi))  # X (4.8)
        # X_e = X_l - X (4.21), angles wrapped to (-π, π]
        x_e = np.array((l0 - px, l1 - py, l2 - pz, wrap_angle(l3 - phi), wrap_angle(l4 - theta), wrap_angle(l5 - psi)))
        if self._sensor_offset and wrench_frame == 'sensor':
            wrench = self.model.sensor_wrench_in_tool_frame(wrench)  # about the tool point, tool frame
        force = _world_wrench(wrench, wrench_frame, placement)
        xd_e = leader.velocity - velocity  # 4.23
        f_e = force_desired - force  # 4.22
        u = leader.acceleration + self._k_pd * xd_e  # α_p (4.31)
        u += self._k_pp * x_e
        jac_t = jac.T
        if self._use_force:
            pin.cholesky.decompose(model, data)  # M = U D U^T of computeAllTerms' M
            u *= self._s_p  # u = S_p α_p + S_f α_f (4.30), α_f = W K_fp F_e - K_fd Ẋ (4.32)
            u += self._s_f * np.dot(ja, pin.cholesky.solve(model, data, np.dot(jac_t, self._k_fp * f_e)))
            u -= self._k_fd_f * velocity
        rhs = u - ja_dot_qdot
        if self._damping > 0.0:  # damped J_a^-1 = J_a^T (J_a J_a^T + γ I)^-1
            normal = np.dot(ja, ja.T)
            normal += self._damped_eye
            self._llt.compute(normal)
            y = np.dot(ja.T, self._llt.solve(rhs))
        else:
            y = np.linalg.solve(ja, rhs)
        tau = pin.rnea(model, data, q, qd, y)  # M y + C q̇ + g  (4.29)
        if self._use_force:
            tau += np.dot(jac_t, force)
        if self._redundant:  # + (I - J^T J̄^T) τ_0: steers the self-motion, no task acceleration
            mass = data.M.copy()
            mass[self._lower] = mass.T[self._lower]
            tau += self._posture.torque(mass, jac, q, qd)
        self._euler = (phi, theta, psi)
        return HybridOutput(tau, pose, velocity, x_e, xd_e, f_e, u, force)
