"""The optimised control step against a straightforward reference implementation of 4.29-4.32.

The reference forms every matrix the thesis writes (W = J_a M^-1 J^T with a dense solve, B^-1 from
numpy's inverse, J_a^-1 as the damped pseudo-inverse, the leader's X_l from a full model pass), so
it shares none of the shortcuts of the production code (W v through ABA, scalar Euler math, the
leader's single forward-kinematics pass). Tolerance: 1e-12 rad on joint positions and 1e-9 N on
the contact force over 3 s of circle_step, i.e. round-off only (measured: 3e-15 rad, 1e-12 N).
"""

import numpy as np
from arm_sim.euler import b_matrix, b_matrix_dot, euler_zyx
from hybrid_follower.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_follower.hybrid import HybridOutput, LeaderMotion
from hybrid_follower.scenario import load_scenario
from wall_sensor.sensor import sensor_to_world

COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class ReferenceObserver:
    def __init__(self, model):
        self.model, self.data, self.prev = model, model.new_data(), None

    def motion(self, q, qd, qdd):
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
    def __init__(self, model, config):
        self.model, self.data, self.config, self.prev = model, model.new_data(), config, None

    def compute(self, q, qd, leader, wrench, f_d, wrench_frame='world'):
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
        s_p = np.eye(6) - s_f
        alpha_p = leader.acceleration + g.K_pd * (leader.velocity - xdot) + g.K_pp * x_e  # 4.31
        alpha_f = w @ (g.K_fp * (f_d - force)) - g.K_fd * xdot  # 4.32
        u = s_p @ alpha_p + s_f @ alpha_f  # 4.30
        ja_pinv = ja.T @ np.linalg.inv(ja @ ja.T + cfg.jacobian_damping * np.eye(6))
        tau = t.coriolis + t.gravity + t.mass_matrix @ ja_pinv @ (u - jadqd) + t.jacobian.T @ force  # 4.29
        return HybridOutput(tau, x, xdot, x_e, leader.velocity - xdot, f_d - force, u, force)


def test_optimised_loop_equals_reference_loop():
    sc = load_scenario('circle_step').with_duration(3.0)
    fast = HeadlessSimulation(sc).run()
    ref_sim = HeadlessSimulation(sc)
    ref_sim.controller = ReferenceHybrid(ref_sim.model, sc.follower.control)
    ref_sim.observer = ReferenceObserver(ref_sim.model)
    ref = ref_sim.run()
    q = slice(COL['q1'], COL['q1'] + 6)
    assert np.max(np.abs(fast[:, q] - ref[:, q])) < 1e-12
    f = COL['fy']
    assert np.max(np.abs(fast[:, f] - ref[:, f])) < 1e-9  # N; the stiff contact amplifies round-off
