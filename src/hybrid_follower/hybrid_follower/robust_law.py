"""``hybrid_robust``: the thesis's law (4.29-4.32) with six switchable extensions for real contact.

With every switch off it is :class:`hybrid_follower.hybrid.HybridController` bit for bit (the same
operations in the same order; ``test/test_robust_law.py`` checks the torque of whole runs). On the force
axes n (S_f = 1), with w = e_n^T W e_n, F_n the normal component of F (world), T the period:

R.1 contact transition (``contact_transition``). Before contact the normal axis is velocity-controlled,
    α_f,n = K_fd (v_a - ẏ_n), v_a = sign(F_d) min(v_free, v_c + g_b max(0, s - s_g)), s the distance to
    the expected surface (the leader's X_l,n), v_c = β |F_d| / p(k_max): p(k) = max over the first period
    of [k, d] e^{Aτ} [0, 1]^T, the first-period impact force per unit contact speed of the stability tool
    (≈ d + k T for small √(wk) T, ≈ √(k/w) + d for a stiff wall), taken at the schedule box's smallest w
    and both its wall dampings, so the impact stays below β |F_d| on every wall up to k_max over the box.
    Contact: |F_n| > f_on; loss: |F_n| < f_off for t_loss, then the approach
    resumes at v_a (no acceleration into free space). In contact F_d is replaced by F_ref, ramped from
    the force at contact toward F_d at ≤ r N/s (every F_d step becomes a ramp).
R.2 unknown stiffness and delay (``gain_schedule``): k̂ by RLS on F_n = k y + d ẏ + c in contact, D̂ from
    ``observe_wrench_age``; (K_fp, K_fd, K_fi) on the normal from the table of
    :mod:`hybrid_follower.gain_schedule` at (k̂, D̂) in contact; Table A.3 in free space. Guaranteed (frozen
    1-D model, radius < 1 over the box): k <= 1.78e5 N/m with D = 0..2, and up to 1e6 N/m on damped walls
    (d = 50); the stiff (k >= 3.16e5), undamped corner is outside the guaranteed region (docs/robust_law.md).
R.3 model error (``force_integral``): the force error becomes F_e + K_fi z_k in R.4 (|K_fi z_k| ≤ L), then
    z_{k+1} = z_k + T (F_ref - F_n) in contact only (frozen outside): the loop of the schedule's model.
R.4 friction (``select_force_error``): α_f = W K_fp S_f (F_e + K_fi z) - K_fd Ẋ. 4.32 applies W to the whole
    F_e, so tangential forces (friction, F_d = 0 there) reach the normal through W_nj; with S_f first the
    normal sees only W_nn K_fp F_e,n. It equals 4.32 whenever F_e lies in range(S_f) (the thesis's
    frictionless wall). J^T F still cancels the whole measured F in 4.29.
R.5 tool and tare (``tool_compensation``): reading w_s - [R_s^T m g; c × R_s^T m g] - b, b the mean of the
    compensated free-space reading over the first ``tare_time_s`` (the normal axis is held still while
    taring; no contact decisions meanwhile; afterwards f_on >= 5 σ̂, f_off >= 3 σ̂ with σ̂ the reading's
    standard deviation over that window; a reading above ``tare_max_force_N`` is contact, never averaged in:
    it ends the window), and τ += -J^T [m g; r × m g] (the controller's arm model has no tool).
R.6 orientation (``rotation_error``): e_o = θ u from the quaternion of R_l R^T (sign kept continuous from
    step to step; starting at θ = π, the direction of hybrid_thesis's Euler error, u · B(Θ) X_e,o >= 0), α_o = ω̇_l +
    K_pd (ω_l - ω) + K_pp e_o on the rotational S_p axes with the geometric rows of J (no Euler
    singularity in the law: at |cos θ| < min_cos_theta the reported Θ̇ uses a clamped cos θ, counted in
    ``euler_clamped``, instead of raising); the reported pose, Ẋ and X_e stay Euler (HybridOutput unchanged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import eigenpy
import numpy as np
import pinocchio as pin
from arm_sim.euler import (
    b_inverse_entries,
    b_matrix,
    b_matrix_dot,
    euler_acceleration_entries,
    euler_trig,
    euler_zyx_entries,
    rotation_zyx,
    wrap_angle,
)
from arm_sim.model import LWA, ArmModel
from arm_sim.task_space import NullspacePosture
from hybrid_common.force_axis import plant_discretisation

from hybrid_follower.contact_estimation import (
    ContactDetector,
    DelayEstimator,
    ForceRamp,
    SensorTare,
    StiffnessEstimator,
)
from hybrid_follower.gain_schedule import ScheduleSpec, build_schedule
from hybrid_follower.hybrid import HybridConfig, HybridOutput, LeaderMotion, _world_wrench

SWITCHES = (
    'contact_transition',
    'gain_schedule',
    'force_integral',
    'select_force_error',
    'tool_compensation',
    'rotation_error',
)
"""The extensions R.1-R.6 (``controllers.hybrid_robust`` booleans), in the order of the module docstring."""


@dataclass(frozen=True)
class RobustParams:
    """The validated ``hybrid_robust`` parameters (see config/controllers.yaml for each one's meaning)."""

    switches: dict[str, bool]
    approach_speed_m_s: float
    guard_distance_m: float
    guard_gain_per_s: float
    impact_fraction: float
    stiffness_max_N_m: float
    contact_on_N: float
    contact_off_N: float
    contact_loss_s: float
    force_rate_N_s: float
    stiffness_prior_N_m: float
    forgetting: float
    delay_window: int
    integral_gain: float
    integral_limit_N: float
    tool_mass_kg: float
    tool_center_of_mass_m: np.ndarray
    tare_time_s: float
    tare_max_force_N: float
    schedule: ScheduleSpec

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> RobustParams:
        """From :func:`hybrid_follower.controller_params.controller_parameters`' dict."""
        tool = p['tool']
        return cls(
            {s: bool(p[s]) for s in SWITCHES},
            p['approach_speed_m_s'],
            p['guard_distance_m'],
            p['guard_gain_per_s'],
            p['impact_fraction'],
            p['stiffness_max_N_m'],
            p['contact_on_N'],
            p['contact_off_N'],
            p['contact_loss_s'],
            p['force_rate_N_s'],
            p['stiffness_prior_N_m'],
            p['forgetting'],
            int(p['delay_window']),
            p['integral_gain_per_s'],
            p['integral_limit_N'],
            float(tool['mass']),
            np.asarray(tool['center_of_mass'], dtype=float),
            p['tare_time_s'],
            p['tare_max_force_N'],
            ScheduleSpec(mobility=p['schedule_mobility'], damping=p['schedule_damping']),
        )


def impact_force_per_speed(w: float, stiffness: float, damping: float, period: float, points: int = 100) -> float:
    """p(k) of R.1: the largest wall force in the first period after touching at unit speed [N s/m]."""
    row = np.array([stiffness, damping])
    taus = np.linspace(period / points, period, points)
    return float(max(damping, *(row @ plant_discretisation(w, stiffness, damping, t)[0][:, 1] for t in taus)))


def contact_speed_per_newton(params: RobustParams, period: float) -> float:
    """v_c / |F_d| of R.1 [m/(s N)]: β / p(k_max) with p the largest over the schedule's box, its smallest
    mobility w0 / w_spread (p grows as w falls, ≈ √(k/w)) and both of its wall dampings."""
    s = params.schedule
    w_min = s.mobility / s.mobility_spread
    p = max(impact_force_per_speed(w_min, params.stiffness_max_N_m, d, period) for d in (s.damping_min, s.damping))
    return params.impact_fraction / p


class RobustHybridController:
    """The extended law (module docstring); the :class:`hybrid_follower.hybrid.HybridController` interface
    plus :meth:`observe_wrench_age`."""

    name = 'hybrid_robust'

    def __init__(self, model: ArmModel, config: HybridConfig, params: dict[str, Any], period: float) -> None:
        self.model = model
        self.data = model.new_data()
        self.config = config
        self.period = period
        self.params = RobustParams.from_params(params)
        p, on = self.params, self.params.switches
        self.switches = dict(on)
        g = config.gains
        self._s_p = config.selection_position
        self._s_f = config.effective_selection_force
        self._axes = [int(i) for i in np.flatnonzero(self._s_f)]
        self._euler: tuple[float, ...] | None = None
        self._k_pp, self._k_pd, self._k_fp = g.K_pp, g.K_pd, g.K_fp
        self._k_fd_f = self._s_f * g.K_fd
        self._damping = config.jacobian_damping
        self._damped_eye = config.jacobian_damping * np.eye(6)
        self._llt = eigenpy.LLT(6)
        self._euler_map = np.eye(6)
        self._euler_map[3, 5] = 1.0
        self._euler_map[4, 5] = self._euler_map[5, 5] = 0.0
        self._redundant = model.n_joints > 6
        self._sensor_offset = model.sensor_in_tool is not None
        self._posture = NullspacePosture(
            config.nullspace, model.rest_posture, model.n_joints, config.jacobian_damping, 'follower.nullspace'
        )
        if self._redundant:
            self._lower = np.tril_indices(model.n_joints, -1)
        self._any = any(on.values())
        self._contact_speed_per_N = contact_speed_per_newton(p, period)
        self.euler_clamped = 0  # R.6: steps whose reported Euler rates used a clamped cos θ (|cos θ| < min)
        self.schedule = build_schedule(p.schedule) if on['gain_schedule'] else None
        self.detector = ContactDetector(p.contact_on_N, p.contact_off_N, p.contact_loss_s, period)
        self.ramp = ForceRamp(p.force_rate_N_s, period)
        self.estimator = StiffnessEstimator(p.stiffness_prior_N_m, p.forgetting, 1e12, 1e14)
        self.delay = DelayEstimator(period, p.delay_window)
        gravity = np.asarray(model.config.gravity, dtype=float)
        window = int(round(p.tare_time_s / period))
        self.tare = SensorTare(p.tool_mass_kg, p.tool_center_of_mass_m, gravity, window, p.tare_max_force_N)
        self._tare_used = False  # a sensor-frame reading went through R.5 (world-frame readings are not tared)
        self.integral = np.zeros(6)
        self._history: list[tuple[float, float]] = []
        self._quat: np.ndarray | None = None
        self._thresholds_set = False

    # --- state ------------------------------------------------------------------------------------
    @property
    def previous_euler(self) -> tuple[float, ...] | None:
        """Θ of the last step (Euler continuity of the reported pose); None before the first."""
        return self._euler

    @previous_euler.setter
    def previous_euler(self, value: Any) -> None:
        self._euler = None if value is None else tuple(float(v) for v in value)

    def reset(self) -> None:
        """Forget every estimate and integrator (and the Euler continuity, a latched rest posture)."""
        self._euler, self._quat = None, None
        self._posture.reset()
        self.detector.reset()
        self.estimator.reset()
        self.delay.reset()
        self.tare.reset()
        self.integral = np.zeros(6)
        self._history = []
        self._thresholds_set = False
        self._tare_used = False
        self.euler_clamped = 0
        self.detector.f_on, self.detector.f_off = self.params.contact_on_N, self.params.contact_off_N

    def observe_wrench_age(self, age_s: float) -> None:
        """The age [s] of the wrench passed to the next :meth:`compute` (R.2's delay estimate)."""
        self.delay.observe(age_s)

    @property
    def stiffness_estimate(self) -> float:
        """k̂ [N/m] (R.2)."""
        return self.estimator.stiffness

    # --- the law ----------------------------------------------------------------------------------
    def compute(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        leader: LeaderMotion,
        wrench: np.ndarray,
        force_desired: np.ndarray,
        wrench_frame: str = 'world',
    ) -> HybridOutput:
        """τ for the measured state (``wrench`` as for HybridController.compute)."""
        on = self.switches
        model, data, fid = self.model.model, self.data, self.model.flange_frame_id
        pin.computeAllTerms(model, data, q, qd)
        jac = pin.getFrameJacobian(model, data, fid, LWA)
        placement = pin.updateFramePlacement(model, data, fid).homogeneous.tolist()
        (r00, _, _, px), (r10, _, _, py), (r20, r21, r22, pz), _ = placement
        b0, b1, b2, b3, b4, b5 = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector.tolist()
        phi, theta, psi = euler_zyx_entries(r00, r10, r20, r21, r22, self._euler)
        if on['rotation_error']:
            cf, sf, ct, st, tt = self._reporting_trig(phi, theta)
        else:
            cf, sf, ct, st, tt = euler_trig(phi, theta, self.config.min_cos_theta)
        t = self._euler_map
        t[3, 3], t[3, 4], t[4, 3], t[4, 4], t[5, 3], t[5, 4] = b_inverse_entries(cf, sf, ct, tt)
        ja = np.dot(t, jac)
        velocity = np.dot(ja, qd)
        _, _, _, dphi, dth, dpsi = velocity.tolist()
        e0, e1, e2 = euler_acceleration_entries(cf, sf, ct, st, tt, dphi, dth, dpsi, b3, b4, b5)
        ja_dot_qdot = np.array((b0, b1, b2, e0, e1, e2))
        l0, l1, l2, l3, l4, l5 = leader.pose.tolist()
        pose = np.array((px, py, pz, phi, theta, psi))
        x_e = np.array((l0 - px, l1 - py, l2 - pz, wrap_angle(l3 - phi), wrap_angle(l4 - theta), wrap_angle(l5 - psi)))
        if on['tool_compensation'] and wrench_frame == 'sensor':
            wrench = self._tared(wrench, placement)
        if self._sensor_offset and wrench_frame == 'sensor':
            wrench = self.model.sensor_wrench_in_tool_frame(wrench)
        force = _world_wrench(wrench, wrench_frame, placement)
        xd_e = leader.velocity - velocity
        f_e = force_desired - force
        u = leader.acceleration + self._k_pd * xd_e
        u += self._k_pp * x_e
        jac_c, jdq = ja, ja_dot_qdot
        if on['rotation_error']:
            jac_c, jdq, u = self._rotation_task(
                jac, ja, qd, leader, placement, (b0, b1, b2, b3, b4, b5), u, (phi, theta, psi), x_e[3:]
            )
        jac_t = jac.T
        pin.cholesky.decompose(model, data)
        u *= self._s_p
        if self._any:
            alpha, damping = self._force_term(jac_c, jac_t, pose, velocity, leader, force, force_desired, f_e)
            u += alpha
            u -= damping
        else:
            u += self._s_f * np.dot(ja, pin.cholesky.solve(model, data, np.dot(jac_t, self._k_fp * f_e)))
            u -= self._k_fd_f * velocity
        rhs = u - jdq
        if self._damping > 0.0:
            normal = np.dot(jac_c, jac_c.T)
            normal += self._damped_eye
            self._llt.compute(normal)
            y = np.dot(jac_c.T, self._llt.solve(rhs))
        else:
            y = np.linalg.solve(jac_c, rhs)
        tau = pin.rnea(model, data, q, qd, y)
        tau += np.dot(jac_t, force)
        if on['tool_compensation'] and self.tare.mass > 0.0:
            rot = np.array([row[:3] for row in placement[:3]])
            tau += self.tare.hold_torque(jac, self._sensor_rotation(rot), rot @ self._sensor_origin())
        if self._redundant:
            mass = data.M.copy()
            mass[self._lower] = mass.T[self._lower]
            tau += self._posture.torque(mass, jac, q, qd)
        self._euler = (phi, theta, psi)
        return HybridOutput(tau, pose, velocity, x_e, xd_e, f_e, u, force)

    # --- R.1 - R.4: the force axes ----------------------------------------------------------------
    def _force_term(
        self,
        jac_c: np.ndarray,
        jac_t: np.ndarray,
        pose: np.ndarray,
        velocity: np.ndarray,
        leader: LeaderMotion,
        force: np.ndarray,
        force_desired: np.ndarray,
        f_e: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """S_f α_f with the enabled extensions as (force term, damping term): S_f W K_fp F_e and S_f K_fd Ẋ
        of 4.32 when R.1-R.4 are off."""
        on, p = self.switches, self.params
        model, data = self.model.model, self.data
        k_fp = np.array(self._k_fp, dtype=float)
        k_fd = np.array(self._k_fd_f, dtype=float)
        f_err = np.array(f_e)
        approach = np.zeros(6)
        approaching = np.zeros(6, dtype=bool)
        for n in self._axes:
            in_contact = self._contact(n, pose, velocity, force)
            if on['contact_transition']:
                if not in_contact:
                    approaching[n] = True
                    approach[n] = self._approach_speed(n, pose, leader, float(force_desired[n]))
                else:
                    f_err[n] = self.ramp.update(float(force_desired[n])) - force[n]
            if in_contact and on['gain_schedule'] and self.schedule is not None:
                k_fp[n], kfd, kfi = self.schedule.gains(self.estimator.stiffness, self.delay.steps)
                k_fd[n] = kfd
            else:
                kfi = p.integral_gain
            if on['force_integral']:
                # R.3: the command uses z_k (|K_fi z_k| <= L for this step's K_fi), then z_{k+1} = z_k + T (F_ref - F_n)
                bound = p.integral_limit_N / max(kfi, 1e-9)
                z = min(max(float(self.integral[n]), -bound), bound)
                if in_contact:
                    self.integral[n] = min(max(z + self.period * f_err[n], -bound), bound)
                f_err[n] += kfi * z
        if on['select_force_error']:
            f_err = self._s_f * f_err
        if approaching.any():
            f_err = np.where(approaching, 0.0, f_err)
        alpha = self._s_f * np.dot(jac_c, pin.cholesky.solve(model, data, np.dot(jac_t, k_fp * f_err)))
        return alpha, k_fd * np.where(approaching, velocity - approach, velocity)

    def _contact(self, n: int, pose: np.ndarray, velocity: np.ndarray, force: np.ndarray) -> bool:
        """R.1's detector and R.2's estimator for axis ``n`` (one force axis: the first one drives both)."""
        if self._taring():
            return False  # no contact decisions on an untared reading (R.5 holds the axis still meanwhile)
        if self.switches['tool_compensation'] and not self._thresholds_set:
            sigma = float(self.tare.noise[n])  # R.5's σ̂ of the free-space reading along the normal
            self.detector.f_on = max(self.detector.f_on, 5.0 * sigma)
            self.detector.f_off = max(self.detector.f_off, 3.0 * sigma)
            self._thresholds_set = True
        was = self.detector.in_contact
        in_contact = self.detector.update(float(force[n]))
        if in_contact and not was:
            self.ramp.start(float(force[n]))
            self.estimator.start(float(pose[n]), float(force[n]))
        delay = self.delay.steps
        self._history.append((float(pose[n]), float(velocity[n])))
        del self._history[: max(0, len(self._history) - delay - 1)]
        if in_contact and self.switches['gain_schedule'] and len(self._history) > delay:
            y, yd = self._history[0]
            self.estimator.update(y, yd, float(force[n]))
        return in_contact

    def _approach_speed(self, n: int, pose: np.ndarray, leader: LeaderMotion, force_desired: float) -> float:
        """v_a of R.1 along axis ``n`` (0 while taring and for F_d = 0)."""
        p = self.params
        if force_desired == 0.0 or self._taring():
            return 0.0
        sign = 1.0 if force_desired > 0 else -1.0
        v_c = self._contact_speed_per_N * abs(force_desired)
        distance = sign * (float(leader.pose[n]) - float(pose[n]))
        v = min(p.approach_speed_m_s, v_c + p.guard_gain_per_s * max(0.0, distance - p.guard_distance_m))
        return sign * v

    # --- R.5: the tool and the tare ---------------------------------------------------------------
    def _taring(self) -> bool:
        """True while R.5's bias window is open (only when sensor-frame readings are being tared)."""
        return self.switches['tool_compensation'] and self._tare_used and not self.tare.tared

    def _sensor_origin(self) -> np.ndarray:
        off = self.model.sensor_in_tool
        return np.zeros(3) if off is None else np.asarray(off.translation, dtype=float)

    def _sensor_rotation(self, flange_rotation: np.ndarray) -> np.ndarray:
        off = self.model.sensor_in_tool
        return flange_rotation if off is None else flange_rotation @ off.rotation

    def _tared(self, wrench: np.ndarray, placement: list[list[float]]) -> np.ndarray:
        rot = np.array([row[:3] for row in placement[:3]])
        self._tare_used = True
        return self.tare.compensate(np.asarray(wrench, dtype=float), self._sensor_rotation(rot), not self.detector.ever)

    # --- R.6: orientation from the rotation matrix ------------------------------------------------
    def _reporting_trig(self, phi: float, theta: float) -> tuple[float, float, float, float, float]:
        """euler_trig for the reported Euler rates only (R.6 controls without them): at |cos θ| below
        ``min_cos_theta`` cos θ is clamped to ±min_cos_theta (sign kept) and the step counted in
        ``euler_clamped`` instead of raising; the reported Θ̇ is then not the true rate."""
        limit = self.config.min_cos_theta
        ct = math.cos(theta)
        if abs(ct) < limit:
            self.euler_clamped += 1
            ct = math.copysign(limit, ct)
        st = math.sin(theta)
        return math.cos(phi), math.sin(phi), ct, st, st / ct

    def _rotation_task(
        self,
        jac: np.ndarray,
        ja: np.ndarray,
        qd: np.ndarray,
        leader: LeaderMotion,
        placement: list[list[float]],
        bias: tuple[float, ...],
        u: np.ndarray,
        euler: tuple[float, float, float],
        x_e_euler: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(task Jacobian with the geometric rotational rows, its J̇ q̇ = the flange's classical acceleration
        ``bias`` at q̈ = 0, u with α_o on rows 3-5)."""
        theta_l, dtheta_l, ddtheta_l = leader.pose[3:], leader.velocity[3:], leader.acceleration[3:]
        b = b_matrix(theta_l)
        omega_l = b @ dtheta_l  # ω = B Θ̇ (4.5)
        domega_l = b @ ddtheta_l + b_matrix_dot(theta_l, dtheta_l) @ dtheta_l
        rot = np.array([row[:3] for row in placement[:3]])
        hint = b_matrix(np.array(euler)) @ x_e_euler  # the turn hybrid_thesis's Euler error asks for (ω direction)
        e_o = self._log_error(rotation_zyx(theta_l) @ rot.T, hint)
        omega = jac[3:] @ qd
        jac_c = ja.copy()
        jac_c[3:] = jac[3:]
        out = u.copy()
        out[3:] = domega_l + self._k_pd[3:] * (omega_l - omega) + self._k_pp[3:] * e_o
        return jac_c, np.array(bias), out

    def _log_error(self, r_e: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
        """θ u of R_e = R_l R^T from its unit quaternion, sign continuous across steps (R.6). Within 1e-6 of
        θ = π on the first step, the direction is the one with u · ``hint`` >= 0 (else largest |u_i| > 0)."""
        w = 0.5 * math.sqrt(max(0.0, 1.0 + r_e[0, 0] + r_e[1, 1] + r_e[2, 2]))
        v = np.array([r_e[2, 1] - r_e[1, 2], r_e[0, 2] - r_e[2, 0], r_e[1, 0] - r_e[0, 1]])
        if w > 1e-6:
            v = v / (4.0 * w)
        else:  # near π: the axis from the diagonal, sign from the skew part (or the rule below)
            diag = np.array([r_e[0, 0], r_e[1, 1], r_e[2, 2]])
            axis = np.sqrt(np.maximum(0.0, (diag + 1.0) / 2.0 - w * w))
            i = int(np.argmax(axis))
            signs = np.sign(r_e[i] + r_e[:, i])
            signs[i] = 1.0
            axis = axis * np.where(signs == 0, 1.0, signs)
            v = axis * math.sqrt(max(0.0, 1.0 - w * w)) / max(float(np.linalg.norm(axis)), 1e-300)
            if self._quat is None and hint is not None and float(v @ hint) < 0.0:
                v = -v
        quat = np.array([w, *v])
        if self._quat is not None and float(quat @ self._quat) < 0.0:
            quat = -quat
        self._quat = quat
        s = float(np.linalg.norm(quat[1:]))
        if s < 1e-300:
            return np.zeros(3)
        return 2.0 * math.atan2(s, quat[0]) * quat[1:] / s
