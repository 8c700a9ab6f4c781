"""The follower's hybrid force/motion synchronization controller (thesis 4.29-4.32).

    τ   = C q̇ + g + M J_a^-1 (u - J̇_a q̇) + J^T F          (4.29)
    u   = S_p α_p + S_f α_f                                   (4.30)
    α_p = Ẍ_l + K_pd Ẋ_e + K_pp X_e                          (4.31)
    α_f = W K_fp F_e - K_fd Ẋ,   W = J_a M^-1 J^T              (4.32, 4.17)

X_e = X_l - X, Ẋ_e = Ẋ_l - Ẋ, F_e = F_d - F; X_l is the leader's *measured* pose mapped into the
follower's world frame. F is the measured wrench the flange applies to the environment, world
frame. J_a^-1 is the damped pseudo-inverse J_a^T (J_a J_a^T + γ I)^-1 (thesis chapter 5).

Pure position mode (``controller: position``) is the thesis's: S_p = I, S_f = 0 and the force
measurement is ignored entirely (no J^T F feed-forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import eigenpy
import numpy as np
import pinocchio as pin
from arm_sim.euler import b_dot_times, checked_cos_theta, euler_zyx_entries, wrap_angle
from arm_sim.model import LWA, ArmModel
from arm_sim.task_space import RigidTransform, leader_task_motion
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys, choice

CONTROLLERS = ('hybrid_thesis', 'position')
# Laws it is compared with (hybrid_follower.controllers; build any of them with make_controller()).
COMPARISON_CONTROLLERS = ('raibert_craig', 'yoshikawa', 'parallel', 'impedance', 'admittance')
ALL_CONTROLLERS = CONTROLLERS + COMPARISON_CONTROLLERS


@dataclass(frozen=True)
class HybridGains:
    """Table A.3 of the thesis by default."""

    K_pp: np.ndarray
    K_pd: np.ndarray
    K_fp: np.ndarray
    K_fd: np.ndarray

    @classmethod
    def from_dict(cls, data: dict[str, Any], key: str = 'follower.gains') -> HybridGains:
        data = as_mapping(data, key)
        check_keys(data, key, {'K_pp', 'K_pd', 'K_fp', 'K_fd'})
        return cls(*(as_vector(data[k], f'{key}.{k}', 6, positive=True) for k in ('K_pp', 'K_pd', 'K_fp', 'K_fd')))


@dataclass(frozen=True)
class HybridConfig:
    gains: HybridGains
    selection_force: np.ndarray  # diagonal of S_f (4.19): 1 = force-controlled axis
    controller: str = 'hybrid_thesis'
    jacobian_damping: float = 1e-6  # γ of the damped pseudo-inverse
    min_cos_theta: float = 1e-3  # Euler-representation guard
    # Overrides of a comparison law's gains (merged over config/controllers.yaml); unused by HybridController.
    controller_params: dict[str, Any] | None = None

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
    def from_dict(cls, data: dict[str, Any], key: str = 'follower') -> HybridConfig:
        data = as_mapping(data, key)
        s_f = as_vector(data.get('selection_force'), f'{key}.selection_force', 6)
        if 'selection_position' in data:
            s_p = as_vector(data['selection_position'], f'{key}.selection_position', 6)
            if not np.array_equal(s_p + s_f, np.ones(6)):
                raise ConfigError(f'{key}.selection_position: S_p + S_f must equal I (4.20); '
                                  f'got S_p={s_p.tolist()}, S_f={s_f.tolist()}')
        params = data.get('controller_params')
        if params is not None:
            params = dict(as_mapping(params, f'{key}.controller_params'))
        return cls(HybridGains.from_dict(data.get('gains'), f'{key}.gains'), s_f,
                   choice(data.get('controller', 'hybrid_thesis'), f'{key}.controller', ALL_CONTROLLERS),
                   as_positive(data.get('jacobian_damping', 1e-6), f'{key}.jacobian_damping', allow_zero=True),
                   _min_cos_theta(data.get('min_cos_theta', 1e-3), f'{key}.min_cos_theta'),
                   params)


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
    classical acceleration; the Euler-rate conversion (4.5-4.6) is scalar math
    (:func:`arm_sim.task_space.leader_task_motion` is the same computation on arrays, used when the
    leader base is not the world frame).
    """

    def __init__(self, model: ArmModel, transform: RigidTransform | None = None, min_cos_theta: float = 1e-3) -> None:
        self.model = model
        self.data = model.new_data()
        self.transform = transform or RigidTransform.identity()
        self.min_cos_theta = min_cos_theta
        self._euler: np.ndarray | None = None

    def motion(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> LeaderMotion:
        if not self.transform.is_identity:
            rotation, position, twist, accel = self.model.flange_motion(self.data, q, qd, qdd)
            pose, vel, acc = leader_task_motion(rotation, position, twist, accel, self.transform, self._euler,
                                                self.min_cos_theta)
            self._euler = pose[3:]
            return LeaderMotion(pose, vel, acc)
        model, data, fid = self.model.model, self.data, self.model.flange_frame_id
        pin.forwardKinematics(model, data, q, qd, qdd)
        (r00, _, _, x), (r10, _, _, y), (r20, r21, r22, z), _ = \
            pin.updateFramePlacement(model, data, fid).homogeneous.tolist()
        vx, vy, vz, w0, w1, w2 = pin.getFrameVelocity(model, data, fid, LWA).vector.tolist()
        ax, ay, az, a0, a1, a2 = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector.tolist()
        phi, theta, psi = euler_zyx_entries(r00, r10, r20, r21, r22, self._euler)
        cf, sf, ct, st = _trig(phi, theta, self.min_cos_theta)
        tt = st / ct
        # Θ̇ = B^-1 ω (4.5), Θ̈ = B^-1 (ω̇ - Ḃ Θ̇)
        dphi, dth, dpsi = cf * tt * w0 + sf * tt * w1 + w2, -sf * w0 + cf * w1, (cf * w0 + sf * w1) / ct
        b0, b1, b2 = b_dot_times(cf, sf, ct, st, dphi, dth, dpsi)  # Ḃ Θ̇
        e0, e1, e2 = a0 - b0, a1 - b1, a2 - b2
        self._euler = (phi, theta, psi)
        return LeaderMotion(np.array((x, y, z, phi, theta, psi)), np.array((vx, vy, vz, dphi, dth, dpsi)),
                            np.array((ax, ay, az, cf * tt * e0 + sf * tt * e1 + e2, -sf * e0 + cf * e1,
                                      (cf * e0 + sf * e1) / ct)))


def _trig(phi: float, theta: float, min_cos_theta: float) -> tuple[float, float, float, float]:
    """cos φ, sin φ, cos θ (checked against the Euler singularity), sin θ."""
    ct = checked_cos_theta(theta, min_cos_theta)
    return math.cos(phi), math.sin(phi), ct, math.sin(theta)


class HybridController:
    """Hybrid force/motion synchronization law of the thesis (see module docstring).

    :meth:`compute` is written for speed (it runs every 10 ms on every follower): one
    ``computeAllTerms`` pass gives M, C q̇ + g, J and J̇ q̇ (the classical flange acceleration of that
    pass, which runs at q̈ = 0); W K_fp F_e is M^-1 through the Cholesky factor of that M; the
    damped J_a^-1 is one LLT solve; M y + C q̇ + g is one RNEA pass; the Euler (3-vector) algebra is
    scalar. ``test/test_optimized_equivalence.py`` checks it against a plain implementation that
    forms every matrix of 4.17 and 4.29 (round-off agreement over a whole scenario).
    """

    def __init__(self, model: ArmModel, config: HybridConfig) -> None:
        if config.controller not in CONTROLLERS:
            # Fail loudly rather than run the thesis law under another law's name.
            raise ConfigError(f'follower.controller: {config.controller!r} is not a HybridController law; '
                              'build it with hybrid_follower.controllers.make_controller()')
        self.model = model
        self.data = model.new_data()
        self.config = config
        g = config.gains
        self._s_p = config.selection_position
        self._s_f = config.effective_selection_force
        self._use_force = config.controller != 'position'
        self._euler: tuple[float, float, float] | None = None
        self._k_pp, self._k_pd, self._k_fp = g.K_pp, g.K_pd, g.K_fp
        self._k_fd_f = self._s_f * g.K_fd  # S_f K_fd
        self._damping = config.jacobian_damping
        self._damped_eye = config.jacobian_damping * np.eye(6)
        self._llt = eigenpy.LLT(6)  # reused factorization of J_a J_a^T + γ I
        self._euler_map = np.eye(6)
        self._euler_map[3, 5] = 1.0  # B^-1 row φ̇ = [cφ tθ, sφ tθ, 1]
        self._euler_map[4, 5] = self._euler_map[5, 5] = 0.0

    @property
    def previous_euler(self) -> tuple[float, float, float] | None:
        """Θ of the last step (the reference for Euler-angle continuity); None before the first."""
        return self._euler

    @previous_euler.setter
    def previous_euler(self, value) -> None:
        self._euler = None if value is None else tuple(float(v) for v in value)

    def reset(self) -> None:
        """Forget the Euler continuity (the law has no other internal state)."""
        self._euler = None

    def compute(self, q: np.ndarray, qd: np.ndarray, leader: LeaderMotion, wrench: np.ndarray,
                force_desired: np.ndarray, wrench_frame: str = 'world') -> HybridOutput:
        """τ for the measured state. ``wrench`` is F in the world frame, or with
        ``wrench_frame='sensor'`` the wrist sensor's reading (wrench on the sensor, flange frame)."""
        model, data, fid = self.model.model, self.data, self.model.flange_frame_id
        pin.computeAllTerms(model, data, q, qd)
        jac = pin.getFrameJacobian(model, data, fid, LWA)
        (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), _ = \
            pin.updateFramePlacement(model, data, fid).homogeneous.tolist()
        b0, b1, b2, b3, b4, b5 = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector.tolist()  # J̇ q̇
        phi, theta, psi = euler_zyx_entries(r00, r10, r20, r21, r22, self._euler)
        cf, sf, ct, st = _trig(phi, theta, self.config.min_cos_theta)
        tt = st / ct
        t = self._euler_map  # diag(I, B^-1): J_a = diag(I, B^-1) J (4.11); constant entries set once
        t[3, 3], t[3, 4], t[4, 3], t[4, 4], t[5, 3], t[5, 4] = cf * tt, sf * tt, -sf, cf, cf / ct, sf / ct
        ja = np.dot(t, jac)
        velocity = np.dot(ja, qd)  # Ẋ
        _, _, _, dphi, dth, dpsi = velocity.tolist()
        c0, c1, c2 = b_dot_times(cf, sf, ct, st, dphi, dth, dpsi)  # Ḃ Θ̇
        e0, e1, e2 = b3 - c0, b4 - c1, b5 - c2
        # J̇_a q̇ = [J̇_v q̇; B^-1 (J̇_ω q̇ - Ḃ Θ̇)]
        ja_dot_qdot = np.array((b0, b1, b2, cf * tt * e0 + sf * tt * e1 + e2, -sf * e0 + cf * e1,
                                (cf * e0 + sf * e1) / ct))
        l0, l1, l2, l3, l4, l5 = leader.pose.tolist()
        l3, l4, l5 = l3 - phi, l4 - theta, l5 - psi
        pose = np.array((px, py, pz, phi, theta, psi))
        x_e = np.array((l0 - px, l1 - py, l2 - pz,  # 4.21, angles wrapped to (-π, π]
                        wrap_angle(l3), wrap_angle(l4), wrap_angle(l5)))
        if wrench_frame == 'sensor':  # F = -[R f_s; R m_s]
            f0, f1, f2, m0, m1, m2 = wrench.tolist()
            force = np.array((-(r00 * f0 + r01 * f1 + r02 * f2), -(r10 * f0 + r11 * f1 + r12 * f2),
                              -(r20 * f0 + r21 * f1 + r22 * f2), -(r00 * m0 + r01 * m1 + r02 * m2),
                              -(r10 * m0 + r11 * m1 + r12 * m2), -(r20 * m0 + r21 * m1 + r22 * m2)))
        elif wrench_frame == 'world':
            force = np.array(wrench, dtype=float)
        else:
            raise ValueError(f"wrench_frame: expected 'world' or 'sensor', got {wrench_frame!r}")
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
        self._euler = (phi, theta, psi)
        return HybridOutput(tau, pose, velocity, x_e, xd_e, f_e, u, force)
