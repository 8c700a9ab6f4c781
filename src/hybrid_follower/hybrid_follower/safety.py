"""The follower's safety layer around the hybrid law: watchdog fallbacks, guards, limits (no rclpy).

:class:`SafeController` computes one control step from validated inputs. When every input is fresh
and no guard is active it runs *exactly* the headless loop's calls (``LeaderObserver.motion``,
``HybridController.compute``, ``saturate``, in that order, on the same values), so lockstep stays
bit-identical to headless. Otherwise it replaces or modifies the command and says why in
``flags`` (bits :data:`FLAGS`):

``leader_stale``           leader data missing (the caller decides staleness): hold the last
                           synchronized leader pose X_l with Ẋ_l = Ẍ_l = 0 through the hybrid law
                           (inverse dynamics with gravity/Coriolis compensation, K_pp/K_pd = spring
                           and damping on the S_p axes), and keep F_d on the force axes at the last
                           value used while synchronized (the measured force keeps the force loop
                           closed). Before any leader sample: the joint hold (``arm_sim.hold``).
``wrench_stale``           wrench missing: the force axes switch to position control holding the
                           pose they had at the last valid wrench, with the law's position gains and
                           without the J^T F term (no measurement to compensate); S_p axes keep
                           following the leader. The contact then relaxes (the wall pushes the arm
                           back against the PD) instead of pressing blind. Before any wrench: joint hold.
``state_stale``            (set by the node's watchdog; no command, the plant's own hold applies)
``kinematic_singularity``  σ_min(J) < ``min_singular_value`` σ_s: the damped inverse uses
                           γ = max(γ_scenario, σ_s²), which bounds its gain by 1/(2 σ_s). With the
                           defaults (σ_s = 1e-3, γ = 1e-6) the command is unchanged: flag only.
``euler_singularity``      |cos θ| < ``euler_guard_cos`` (or the core's EulerSingularityError): if the
                           leader's pose is in the band, hold as for ``leader_stale``; if the
                           follower's own pose is, the joint hold pulls it back to the last
                           configuration that was outside the band (``q_safe``).
``force_limit``            |F| > ``max_contact_force``: back off until |F| < ``force_release_ratio``
                           × limit. Hybrid: F_d's force part is set to 0 (the force law retracts at
                           its approach dynamics). Pure position mode (which ignores F by
                           definition): the joint hold returns to ``q_safe``. Any |F_d| above the
                           limit is clipped to it (flagged too).
``non_finite``             the law produced a non-finite value (or a singular linear solve): the
                           joint hold to ``q_safe`` is published instead; if even that is
                           non-finite, no command (mode FAULT).
``saturated``              a joint torque was clipped to the robot's torque limits.

Mode (status [31]): 0 hybrid, 1 hybrid with target override, 2 pure position, 3 fault (no command
published), 4 safe (a watchdog or guard replaced or modified the law's command; see flags).
Recovery is automatic: every step starts from the nominal law again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import eigenpy
import numpy as np
from arm_sim.euler import EulerSingularityError
from arm_sim.hold import DEFAULT_DAMPING, DEFAULT_STIFFNESS, joint_hold_torque
from arm_sim.model import ArmModel
from arm_sim.plant import saturate
from hybrid_common.validation import DROP_REASONS, all_finite

from hybrid_follower.controllers import make_controller
from hybrid_follower.hybrid import HybridConfig, HybridController, HybridOutput, LeaderMotion, LeaderObserver

FLAGS: tuple[str, ...] = ('leader_stale', 'wrench_stale', 'state_stale', 'kinematic_singularity',
                          'euler_singularity', 'force_limit', 'non_finite', 'saturated')
FLAG = {name: 1 << i for i, name in enumerate(FLAGS)}
"""Bit of each flag in status ``flags``."""

MODE_HYBRID, MODE_OVERRIDE, MODE_POSITION, MODE_FAULT, MODE_SAFE = 0, 1, 2, 3, 4
MODES = {MODE_HYBRID: 'hybrid', MODE_OVERRIDE: 'override', MODE_POSITION: 'position', MODE_FAULT: 'fault',
         MODE_SAFE: 'safe'}

STATUS_LAYOUT: tuple[str, ...] = (
    ('stamp_s',)
    + tuple(f'x_e{i}' for i in range(1, 7)) + tuple(f'xd_e{i}' for i in range(1, 7))
    + tuple(f'f_e{i}' for i in range(1, 7)) + tuple(f'f{i}' for i in range(1, 7))
    + tuple(f'f_d{i}' for i in range(1, 7))
    + ('mode', 'dropped', 'saturated')
    + tuple(f'dropped_{r}' for r in DROP_REASONS)
    + ('flags',)
    + tuple(f'{f}_steps' for f in FLAGS)
    + ('leader_age_s', 'wrench_age_s')
)
"""Names of the ``/<follower>/status`` entries, in order (documented in ``follower_node``)."""
STATUS_INDEX = {name: i for i, name in enumerate(STATUS_LAYOUT)}
STATUS_FD_SLICE = slice(25, 31)
STATUS_DROPPED_INDEX = 32
STATUS_SATURATED_INDEX = 33
STATUS_REASONS_SLICE = slice(STATUS_INDEX[f'dropped_{DROP_REASONS[0]}'],
                             STATUS_INDEX[f'dropped_{DROP_REASONS[-1]}'] + 1)
STATUS_FLAGS_INDEX = STATUS_INDEX['flags']
STATUS_FLAG_STEPS_SLICE = slice(STATUS_INDEX[f'{FLAGS[0]}_steps'], STATUS_INDEX[f'{FLAGS[-1]}_steps'] + 1)


def flag_names(flags: int) -> list[str]:
    return [name for name in FLAGS if int(flags) & FLAG[name]]


# --- parameters ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SafetyParams:
    """Watchdog and guard parameters of the follower node (names = its ROS parameters)."""

    leader_stale_periods: int = 3  # leader data older than this many control periods -> hold
    wrench_stale_periods: int = 3  # wrench older -> force axes fall back
    state_stale_periods: int = 3  # own state older (realtime watchdog) -> reported, no command
    max_lead_periods: int = 10  # a stamp further ahead of the current step is 'stamp_future'
    min_singular_value: float = 1e-3  # σ_s of the kinematic-singularity guard
    euler_guard_cos: float = 0.02  # |cos θ| below this -> Euler guard
    max_contact_force: float = 100.0  # N; |F| above -> back off
    force_release_ratio: float = 0.8  # back-off ends when |F| < ratio * max_contact_force
    hold_stiffness: float = DEFAULT_STIFFNESS  # 1/s², joint hold
    hold_damping: float = DEFAULT_DAMPING  # 1/s, joint hold

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


_INT_PARAMS = {'leader_stale_periods', 'wrench_stale_periods', 'state_stale_periods', 'max_lead_periods'}
_RATIO_PARAMS = {'force_release_ratio', 'euler_guard_cos'}
_NONNEG_PARAMS = {'min_singular_value', 'hold_stiffness'}
PARAMETER_DOCS = {
    'leader_stale_periods': 'an integer >= 1 (control periods)',
    'wrench_stale_periods': 'an integer >= 1 (control periods)',
    'state_stale_periods': 'an integer >= 1 (control periods)',
    'max_lead_periods': 'an integer >= 1 (control periods)',
    'min_singular_value': 'a finite number >= 0 (0 disables the kinematic guard)',
    'euler_guard_cos': 'a number in [0, 1) (0 = only the core singularity check)',
    'max_contact_force': 'a finite positive number [N]',
    'force_release_ratio': 'a number in (0, 1)',
    'hold_stiffness': 'a finite number >= 0 [1/s^2]',
    'hold_damping': 'a finite positive number [1/s]',
}


def check_safety_parameter(name: str, value: Any) -> str | None:
    """None if ``value`` is valid for safety parameter ``name``, else the reason (naming it)."""
    expected = PARAMETER_DOCS[name]
    bad = f"parameter '{name}': expected {expected}, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return bad
    if name in _INT_PARAMS:
        return None if isinstance(value, int) and value >= 1 else bad
    if not math.isfinite(value):
        return bad
    if name == 'force_release_ratio':
        return None if 0 < value < 1 else bad
    if name == 'euler_guard_cos':
        return None if 0 <= value < 1 else bad
    if name in _NONNEG_PARAMS:
        return None if value >= 0 else bad
    return None if value > 0 else bad


def safety_params_from(values: dict[str, Any]) -> SafetyParams:
    """Validated :class:`SafetyParams` (unknown names raise KeyError; bad values ValueError)."""
    for name, value in values.items():
        reason = check_safety_parameter(name, value)
        if reason:
            raise ValueError(reason)
    return replace(SafetyParams(), **{k: (int(v) if k in _INT_PARAMS else float(v)) for k, v in values.items()})


# --- one step --------------------------------------------------------------------------------

@dataclass
class StepOutput:
    torque: np.ndarray | None  # the command (None: none can be given; mode FAULT)
    mode: int
    flags: int
    pose_error: np.ndarray  # NaN where the law was not evaluated
    velocity_error: np.ndarray
    force_error: np.ndarray
    force: np.ndarray  # measured F (world), NaN if unknown
    force_desired: np.ndarray  # F_d used (after hold/limit)
    nominal: bool  # the command is exactly the nominal law's


_NAN6 = np.full(6, np.nan)


class SafeController:
    """The hybrid law with the safety layer (see the module docstring)."""

    def __init__(self, model: ArmModel, config: HybridConfig, observer: LeaderObserver,
                 limits: np.ndarray | None, params: SafetyParams = SafetyParams(), period: float | None = None) -> None:
        """``period``: the control period the comparison laws' integrators use (default 10 ms)."""
        self.model = model
        self.period = period
        self.observer = observer
        self.limits = limits
        self.params = params
        self._data = model.new_data()
        self._euler: np.ndarray | None = None
        self._laws: dict[tuple[str, float], HybridController] = {}
        self.set_config(config)
        self.leader_hold: LeaderMotion | None = None  # last synchronized leader motion
        self.force_desired_hold: np.ndarray | None = None  # last F_d used while synchronized
        self.force_pose: np.ndarray | None = None  # follower pose at the last valid wrench
        self.q_safe: np.ndarray | None = None  # last configuration clear of the Euler band and force limit
        self.backing_off = False
        self.saturated = 0
        self.faults = 0
        self.flag_steps = dict.fromkeys(FLAGS, 0)
        self._llt = eigenpy.LLT(6)

    # --- configuration ----------------------------------------------------------------------
    def set_config(self, config: HybridConfig) -> None:
        """Swap the law's configuration (runtime parameters); Euler continuity is kept."""
        self.config = config
        self._laws.clear()
        self.controller = make_controller(self.model, config, period=self.period)  # the nominal law (any family)
        self._laws[(config.controller, config.jacobian_damping)] = self.controller

    def _law(self, controller: str, damping: float) -> HybridController:
        key = (controller, damping)
        if key not in self._laws:
            self._laws[key] = make_controller(self.model, replace(self.config, controller=controller,
                                                                  jacobian_damping=damping), period=self.period)
        return self._laws[key]

    def _compute(self, law: HybridController, *args, **kwargs) -> HybridOutput:
        law.previous_euler = self._euler  # one Euler-angle continuity for every law instance
        out = law.compute(*args, **kwargs)
        self._euler = law.previous_euler
        return out

    # --- helpers ----------------------------------------------------------------------------
    def sigma_min(self, q: np.ndarray) -> float:
        """σ_min(J(q)) (diagnostics; the per-step guard uses :meth:`near_singular`)."""
        return float(np.linalg.svd(self.model.jacobian(self._data, q), compute_uv=False)[-1])

    def near_singular(self, q: np.ndarray) -> bool:
        """σ_min(J(q)) < σ_s, without an SVD: σ_min² is the smallest eigenvalue of J J^T, so the
        guard holds exactly when J J^T - σ_s² I is not positive definite (its Cholesky fails)."""
        jac = self.model.jacobian(self._data, q)
        gram = np.dot(jac, jac.T)
        gram.flat[::7] -= self.params.min_singular_value ** 2
        self._llt.compute(gram)
        return self._llt.info() != eigenpy.ComputationInfo.Success

    def joint_hold(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        p = self.params
        return joint_hold_torque(self.model, self._data, q, qd, self.q_safe, p.hold_stiffness, p.hold_damping)

    def _cos_ok(self, theta: float) -> bool:
        return abs(math.cos(theta)) >= self.params.euler_guard_cos

    # --- the step ---------------------------------------------------------------------------
    def step(self, q: np.ndarray, qd: np.ndarray, leader_state: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
             wrench: np.ndarray | None, force_desired: np.ndarray, override: bool = False) -> StepOutput:
        """One control step. ``leader_state`` = (q_l, q̇_l, q̈_l) or None (stale), ``wrench`` = the
        sensor reading (sensor frame) or None (stale), ``force_desired`` = F_d(t) (override applied)."""
        p = self.params
        flags = 0
        f_d = force_desired

        # 1. leader motion X_l, Ẋ_l, Ẍ_l (or the hold of the last synchronized pose)
        leader = None
        if leader_state is None:
            flags |= FLAG['leader_stale']
        else:
            try:
                leader = self.observer.motion(*leader_state)
            except EulerSingularityError:
                flags |= FLAG['euler_singularity']
            else:
                if not all_finite(leader.pose, leader.velocity, leader.acceleration):
                    flags |= FLAG['non_finite']
                    leader = None
                elif not self._cos_ok(leader.pose[4]):
                    flags |= FLAG['euler_singularity']
                    leader = None
        leader_held = leader is None
        if leader_held:
            if self.leader_hold is not None:
                hold = self.leader_hold
                leader = LeaderMotion(hold.pose.copy(), np.zeros(6), np.zeros(6))
            if self.force_desired_hold is not None and not override:
                f_d = self.force_desired_hold.copy()

        # 2. contact-force limit (|F| = |f| in any frame, so the sensor reading is enough)
        if wrench is not None:
            magnitude = math.hypot(*wrench[:3].tolist())
            if magnitude > p.max_contact_force:
                self.backing_off = True
            elif magnitude < p.force_release_ratio * p.max_contact_force:
                self.backing_off = False
        force_mode = self.config.controller != 'position'
        if self.backing_off:
            flags |= FLAG['force_limit']
            if force_mode:
                f_d = f_d.copy()
                f_d[:3] = 0.0
        norm_fd = math.hypot(*f_d[:3].tolist())
        if norm_fd > p.max_contact_force:
            flags |= FLAG['force_limit']
            f_d = f_d.copy()
            f_d[:3] *= p.max_contact_force / norm_fd

        # 3. the law
        damping = self.config.jacobian_damping
        if p.min_singular_value > 0 and self.near_singular(q):
            flags |= FLAG['kinematic_singularity']
            damping = max(damping, p.min_singular_value ** 2)
        wrench_ok = wrench is not None
        if not wrench_ok:
            flags |= FLAG['wrench_stale']
        result = None
        joint_hold = leader is None  # no synchronized pose yet
        fallback_force_axes = not wrench_ok and force_mode
        if fallback_force_axes and self.force_pose is None:
            joint_hold = True  # never had a wrench: nothing to hold the force axes at
        if not joint_hold:
            try:
                if fallback_force_axes:
                    s_f = self.config.effective_selection_force.astype(bool)
                    reference = LeaderMotion(np.where(s_f, self.force_pose, leader.pose),
                                             np.where(s_f, 0.0, leader.velocity),
                                             np.where(s_f, 0.0, leader.acceleration))
                    result = self._compute(self._law('position', damping), q, qd, reference, np.zeros(6), f_d)
                else:
                    result = self._compute(self._law(self.config.controller, damping), q, qd, leader,
                                           wrench if wrench_ok else np.zeros(6), f_d, wrench_frame='sensor')
            except EulerSingularityError:
                flags |= FLAG['euler_singularity']
                joint_hold = True
            except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError):  # e.g. γ = 0 at a singularity
                flags |= FLAG['non_finite']
                joint_hold = True
                result = None
            else:
                if not all_finite(result.torque):
                    flags |= FLAG['non_finite']
                    joint_hold = True
                elif not self._cos_ok(result.pose[4]):
                    flags |= FLAG['euler_singularity']
                    joint_hold = True
                elif self.backing_off and not force_mode:
                    joint_hold = True  # pure position mode: back off to the last configuration under the limit
        if joint_hold:
            torque = self.joint_hold(q, qd)
            if not all_finite(torque):
                flags |= FLAG['non_finite']
                torque = None
        else:
            torque = result.torque

        # 4. limits and bookkeeping
        if torque is not None:
            torque, clipped = saturate(torque, self.limits)
            if clipped:
                flags |= FLAG['saturated']
                self.saturated += 1
        nominal = (torque is not None and not joint_hold and not leader_held and not fallback_force_axes
                   and f_d is force_desired and damping == self.config.jacobian_damping)
        if result is not None and not joint_hold:
            if not leader_held:
                self.leader_hold = leader
                self.force_desired_hold = np.array(f_d, dtype=float)
            if wrench_ok:
                self.force_pose = result.pose.copy()
            if not self.backing_off:
                self.q_safe = np.array(q, dtype=float)
        elif self.q_safe is None and not flags & (FLAG['euler_singularity'] | FLAG['non_finite']):
            self.q_safe = np.array(q, dtype=float)  # first step, no data yet: hold where it started
        if flags & (FLAG['euler_singularity'] | FLAG['non_finite']):
            self.faults += 1
        for name in FLAGS:
            if flags & FLAG[name]:
                self.flag_steps[name] += 1

        if torque is None:
            mode = MODE_FAULT
        elif not nominal:
            mode = MODE_SAFE
        elif self.config.controller == 'position':
            mode = MODE_POSITION
        else:
            mode = MODE_OVERRIDE if override else MODE_HYBRID
        if result is None or joint_hold:
            x_e = xd_e = f_e = force = _NAN6
        else:
            x_e, xd_e = result.pose_error, result.velocity_error
            f_e, force = (result.force_error, result.force) if wrench_ok else (_NAN6, _NAN6)
        return StepOutput(torque, mode, flags, x_e, xd_e, f_e, force, np.asarray(f_d, dtype=float), nominal)
