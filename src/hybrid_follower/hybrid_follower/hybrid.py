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

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from arm_sim.config import ConfigError, as_mapping, as_positive, as_vector, check_keys, choice
from arm_sim.model import ArmModel
from arm_sim.task_space import (
    RigidTransform,
    inverse_dynamics_torque,
    leader_task_motion,
    mobility_times,
    pose_error,
    task_state,
)
from wall_sensor.sensor import sensor_to_world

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
    """Turns the leader's measured joint state into X_l, Ẋ_l, Ẍ_l (keeps its own Euler continuity)."""

    def __init__(self, model: ArmModel, transform: RigidTransform | None = None, min_cos_theta: float = 1e-3) -> None:
        self.model = model
        self.data = model.new_data()
        self.transform = transform or RigidTransform.identity()
        self.min_cos_theta = min_cos_theta
        self._euler: np.ndarray | None = None

    def motion(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> LeaderMotion:
        rotation, position, twist, accel = self.model.flange_motion(self.data, q, qd, qdd)
        pose, vel, acc = leader_task_motion(rotation, position, twist, accel, self.transform, self._euler,
                                            self.min_cos_theta)
        self._euler = pose[3:]
        return LeaderMotion(pose, vel, acc)


class HybridController:
    """Hybrid force/motion synchronization law of the thesis (see module docstring)."""

    def __init__(self, model: ArmModel, config: HybridConfig) -> None:
        if config.controller not in CONTROLLERS:
            # Fail loudly rather than run the thesis law under another law's name.
            raise ConfigError(f'follower.controller: {config.controller!r} is not a HybridController law; '
                              'build it with hybrid_follower.controllers.make_controller()')
        self.model = model
        self.data = model.new_data()
        self.config = config
        self._s_p = config.selection_position
        self._s_f = config.effective_selection_force
        self._use_force = config.controller != 'position'
        self._euler: np.ndarray | None = None

    def compute(self, q: np.ndarray, qd: np.ndarray, leader: LeaderMotion, wrench: np.ndarray,
                force_desired: np.ndarray, wrench_frame: str = 'world') -> HybridOutput:
        """τ for the measured state. ``wrench`` is F in the world frame, or with
        ``wrench_frame='sensor'`` the wrist sensor's reading (wrench on the sensor, flange frame)."""
        g = self.config.gains
        terms = self.model.terms(self.data, q, qd)
        force = sensor_to_world(wrench, terms.rotation) if wrench_frame == 'sensor' else np.asarray(wrench, dtype=float)
        state = task_state(terms, qd, self._euler, self.config.min_cos_theta)
        self._euler = state.pose[3:]
        x_e = pose_error(leader.pose, state.pose)  # 4.21
        xd_e = leader.velocity - state.velocity  # 4.23
        alpha_p = leader.acceleration + g.K_pd * xd_e + g.K_pp * x_e  # 4.31
        f_e = force_desired - force  # 4.22
        if self._use_force:
            w_f = mobility_times(self.model.model, self.data, q, terms, state.analytical_jacobian, g.K_fp * f_e)
            alpha_f = w_f - g.K_fd * state.velocity  # 4.32: W K_fp F_e - K_fd Ẋ  (W of 4.17)
            u = self._s_p * alpha_p + self._s_f * alpha_f  # 4.30
        else:
            u = alpha_p
        tau = inverse_dynamics_torque(terms, state, u, self.config.jacobian_damping)  # 4.29
        if self._use_force:
            tau = tau + terms.jacobian.T @ force
        return HybridOutput(tau, state.pose, state.velocity, x_e, xd_e, f_e, u, force)
