"""Plain reference implementation of the thesis law (4.29-4.32) and of the leader's task motion.

It forms every matrix the thesis writes - W = J_a M^-1 J^T with a dense solve (4.17), B^-1 by
numpy's inverse (4.6), J_a (4.11), the damped pseudo-inverse J_a^T (J_a J_a^T + γ I)^-1 (chapter 5),
the leader's X_l from a full model pass - and shares none of the shortcuts of
:class:`hybrid_follower.hybrid.HybridController` (Cholesky/RNEA passes, scalar Euler algebra, one
forward-kinematics pass for the leader). It is the oracle of ``test/test_optimized_equivalence.py``
and the "before" column of ``scripts/bench.py``; it is not used by any node.
"""

from __future__ import annotations

import numpy as np
from arm_sim.euler import b_matrix, b_matrix_dot, euler_zyx
from arm_sim.model import ArmModel
from wall_sensor.sensor import sensor_to_world

from hybrid_follower.hybrid import HybridConfig, HybridOutput, LeaderMotion


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


class ReferenceObserver:
    """X_l, Ẋ_l, Ẍ_l of the leader (identity leader-to-world transform)."""

    def __init__(self, model: ArmModel) -> None:
        self.model, self.data, self.prev = model, model.new_data(), None

    def motion(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> LeaderMotion:
        t = self.model.terms(self.data, q, qd)
        theta = euler_zyx(t.rotation, self.prev)
        self.prev = theta
        b_inv = np.linalg.inv(b_matrix(theta))
        ja = np.vstack([t.jacobian[:3], b_inv @ t.jacobian[3:]])
        omega = t.jacobian[3:] @ qd
        theta_dot = b_inv @ omega
        euler_bias = b_inv @ (t.jdot_qdot[3:] - b_matrix_dot(theta, theta_dot) @ theta_dot)
        jadqd = np.concatenate([t.jdot_qdot[:3], euler_bias])
        return LeaderMotion(np.concatenate([t.position, theta]), ja @ qd, ja @ qdd + jadqd)


class ReferenceHybrid:
    """τ of 4.29-4.32, every matrix formed."""

    def __init__(self, model: ArmModel, config: HybridConfig) -> None:
        self.model, self.data, self.config, self.prev = model, model.new_data(), config, None

    def compute(self, q: np.ndarray, qd: np.ndarray, leader: LeaderMotion, wrench: np.ndarray, f_d: np.ndarray,
                wrench_frame: str = 'world') -> HybridOutput:
        g, cfg = self.config.gains, self.config
        t = self.model.terms(self.data, q, qd)
        force = sensor_to_world(wrench, t.rotation) if wrench_frame == 'sensor' else wrench
        theta = euler_zyx(t.rotation, self.prev)
        self.prev = theta
        b_inv = np.linalg.inv(b_matrix(theta))
        ja = np.vstack([t.jacobian[:3], b_inv @ t.jacobian[3:]])  # 4.11
        xdot = ja @ qd
        jadqd = np.concatenate([t.jdot_qdot[:3], b_inv @ (t.jdot_qdot[3:] - b_matrix_dot(theta, xdot[3:]) @ xdot[3:])])
        x = np.concatenate([t.position, theta])
        x_e = leader.pose - x
        x_e[3:] = wrap(x_e[3:])
        w = ja @ np.linalg.solve(t.mass_matrix, t.jacobian.T)  # 4.17
        s_f = np.diag(cfg.effective_selection_force)
        s_p = np.diag(cfg.selection_position)
        alpha_p = leader.acceleration + g.K_pd * (leader.velocity - xdot) + g.K_pp * x_e  # 4.31
        alpha_f = w @ (g.K_fp * (f_d - force)) - g.K_fd * xdot  # 4.32
        u = s_p @ alpha_p + s_f @ alpha_f  # 4.30
        ja_pinv = ja.T @ np.linalg.inv(ja @ ja.T + cfg.jacobian_damping * np.eye(6))
        tau = t.coriolis + t.gravity + t.mass_matrix @ ja_pinv @ (u - jadqd)  # 4.29
        if cfg.controller != 'position':  # pure position mode ignores F (no J^T F)
            tau = tau + t.jacobian.T @ force
        return HybridOutput(tau, x, xdot, x_e, leader.velocity - xdot, f_d - force, u, force)
