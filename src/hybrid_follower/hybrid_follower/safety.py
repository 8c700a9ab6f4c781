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
``resync``                 after a gap (the node's own steps jumped by more than
                           ``resync_after_periods``: this controller or its plant stalled; or the
                           leader was held that long) the leader reference the law gets is blended
                           from the last synchronized pose to the leader's over ``resync_time_s``
                           (:class:`Resynchronization`): the follower catches up along a smooth
                           path instead of stepping at a pose up to a stall's worth of motion away
                           (measured before: 320 mm steps, 12 rad/s joint speeds and lost contact).

Mode (:data:`MODES`; the ``mode`` key of the follower's ``/diagnostics`` status, by name): hybrid,
override (hybrid with the target_wrench override), position (pure position mode), fault (no command
published), safe (a watchdog or guard replaced or modified the law's command; see the flags).
Recovery is automatic: every step starts from the nominal law again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import eigenpy
import numpy as np
from arm_sim.euler import EulerSingularityError
from arm_sim.hold import joint_hold_torque
from arm_sim.model import ArmModel
from arm_sim.plant import saturate
from hybrid_common.validation import all_finite

from hybrid_follower.controllers import make_controller
from hybrid_follower.hybrid import HybridConfig, HybridController, HybridOutput, LeaderMotion, LeaderObserver
from hybrid_follower.safety_params import PARAMETER_DOCS as PARAMETER_DOCS  # re-exported: the safety API
from hybrid_follower.safety_params import SafetyParams
from hybrid_follower.safety_params import check_safety_parameter as check_safety_parameter
from hybrid_follower.safety_params import safety_params_from as safety_params_from

FLAGS: tuple[str, ...] = (
    'leader_stale',
    'wrench_stale',
    'state_stale',
    'kinematic_singularity',
    'euler_singularity',
    'force_limit',
    'non_finite',
    'saturated',
    'resync',
)
FLAG = {name: 1 << i for i, name in enumerate(FLAGS)}
"""Bit of each flag in a step's flag word (reported by name in the ``flags`` key of ``/diagnostics``)."""

MODE_HYBRID, MODE_OVERRIDE, MODE_POSITION, MODE_FAULT, MODE_SAFE = 0, 1, 2, 3, 4
MODES = {
    MODE_HYBRID: 'hybrid',
    MODE_OVERRIDE: 'override',
    MODE_POSITION: 'position',
    MODE_FAULT: 'fault',
    MODE_SAFE: 'safe',
}


def flag_names(flags: int) -> list[str]:
    return [name for name in FLAGS if int(flags) & FLAG[name]]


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


class Resynchronization:
    """The blend X_r = X_0 + s(τ) (X_l - X_0), τ = i / n, with the quintic s = 10τ³ - 15τ⁴ + 6τ⁵ (zero
    speed and acceleration at both ends), X_0 the last synchronized leader pose; its derivatives
    Ẋ_r = s Ẋ_l + ṡ (X_l - X_0), Ẍ_r = s Ẍ_l + 2 ṡ Ẋ_l + s̈ (X_l - X_0). Step i = 1 .. n, then done."""

    def __init__(self, start_pose: np.ndarray, steps: int, period: float) -> None:
        if steps < 1 or not period > 0:
            raise ValueError(f'Resynchronization: expected steps >= 1 and period > 0, got {steps!r}, {period!r}')
        self.start_pose = np.array(start_pose, dtype=float)
        self.steps = steps
        self.duration = steps * period
        self.i = 0

    @property
    def done(self) -> bool:
        return self.i >= self.steps

    def reference(self, leader: LeaderMotion) -> LeaderMotion:
        """The blended reference for this step's leader motion (advances the blend one step)."""
        self.i += 1
        tau = min(self.i / self.steps, 1.0)
        blend = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        rate = 30.0 * tau**2 * (1.0 - tau) ** 2 / self.duration
        curvature = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / self.duration**2
        offset = leader.pose - self.start_pose
        return LeaderMotion(
            self.start_pose + blend * offset,
            blend * leader.velocity + rate * offset,
            blend * leader.acceleration + 2.0 * rate * leader.velocity + curvature * offset,
        )


_NAN6 = np.full(6, np.nan)
_DEFAULT_PARAMS = SafetyParams()
_FAULT_FLAGS = FLAG['euler_singularity'] | FLAG['non_finite']
"""Flags that count as a fault (``SafeController.faults``); a first step with one sets no ``q_safe``."""


@dataclass(slots=True)
class _Step:
    """What one :meth:`SafeController.step` has decided so far; each stage reads it and adds to it."""

    force_desired: np.ndarray  # F_d the law gets: the caller's until a hold or limit replaces it
    wrench_ok: bool  # a wrench sample was given
    force_mode: bool  # the law uses F (every law but pure position mode)
    wrench_age_s: float | None = None  # the wrench's age (state stamp - wrench stamp) [s], for observe_wrench_age
    flags: int = 0
    leader: LeaderMotion | None = None  # X_l, Ẋ_l, Ẍ_l the law gets
    leader_held: bool = False  # ``leader`` is the held pose (or None), not this step's sample
    resync: bool = False  # ``leader`` is blended from the last synchronized pose (a resynchronization)
    damping: float = 0.0  # γ the law uses
    fallback_force_axes: bool = False  # stale wrench: the force axes hold their pose by position control
    joint_hold: bool = False  # the command is the joint hold, not the law's
    result: HybridOutput | None = None  # the law's output, if it was evaluated
    torque: np.ndarray | None = None  # the command


class SafeController:
    """The hybrid law with the safety layer (see the module docstring; parameters:
    :class:`hybrid_follower.safety_params.SafetyParams`).

    :meth:`step` runs five stages on one :class:`_Step` record: the leader reference, the force limit,
    the fallback plan, the command (the law or the joint hold, then the torque limits) and the
    bookkeeping that later steps fall back to.
    """

    def __init__(
        self,
        model: ArmModel,
        config: HybridConfig,
        observer: LeaderObserver,
        limits: np.ndarray | None,
        params: SafetyParams = _DEFAULT_PARAMS,
        period: float | None = None,
    ) -> None:
        """``period``: the control period the comparison laws' integrators use (default 10 ms)."""
        self.model = model
        self.period = period
        self.observer = observer
        self.limits = limits
        self.params = params
        self._data = model.new_data()
        self._euler: tuple[float, ...] | np.ndarray | None = None  # Θ of the last step, shared by every law
        self._laws: dict[tuple[str, float], HybridController] = {}
        self.set_config(config)
        self.leader_hold: LeaderMotion | None = None  # last synchronized leader motion
        self.force_desired_hold: np.ndarray | None = None  # last F_d used while synchronized
        self.force_pose: np.ndarray | None = None  # follower pose at the last valid wrench
        self.q_safe: np.ndarray | None = None  # last configuration clear of the Euler band and force limit
        self.backing_off = False
        self.resynchronization: Resynchronization | None = None  # the blend under way, if any
        self.resyncs = 0
        self._held_streak = 0  # consecutive steps with the leader held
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

    def reset_law_state(self) -> None:
        """Forget the laws' internal states: integrators, compliant references, Euler continuity."""
        for law in self._laws.values():
            law.reset()
        self._euler = None

    def _law(self, controller: str, damping: float) -> HybridController:
        key = (controller, damping)
        if key not in self._laws:
            self._laws[key] = make_controller(
                self.model, replace(self.config, controller=controller, jacobian_damping=damping), period=self.period
            )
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
        gram.flat[::7] -= self.params.min_singular_value**2
        self._llt.compute(gram)
        return self._llt.info() != eigenpy.ComputationInfo.Success

    def resynchronize(self) -> None:
        """Start the blend from the last synchronized leader pose to the leader's (the node calls it after a
        gap in its own steps; :meth:`step` after a long leader hold). No-op before any synchronized pose or
        with ``resync_time_s`` 0."""
        period = self.period or 0.01  # unset: the default control period (as for the comparison laws)
        steps = round(self.params.resync_time_s / period)
        if steps >= 1 and self.leader_hold is not None:
            self.resynchronization = Resynchronization(self.leader_hold.pose, steps, period)
            self.resyncs += 1

    def joint_hold(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        p = self.params
        return joint_hold_torque(self.model, self._data, q, qd, self.q_safe, p.hold_stiffness, p.hold_damping)

    def _cos_ok(self, theta: float) -> bool:
        return abs(math.cos(theta)) >= self.params.euler_guard_cos

    # --- the step ---------------------------------------------------------------------------
    def step(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        leader_state: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        wrench: np.ndarray | None,
        force_desired: np.ndarray,
        override: bool = False,
        wrench_age_s: float | None = None,
    ) -> StepOutput:
        """One control step. ``leader_state`` = (q_l, q̇_l, q̈_l) or None (stale), ``wrench`` = the
        sensor reading (sensor frame) or None (stale), ``force_desired`` = F_d(t) (override applied),
        ``wrench_age_s`` = the reading's age [s], told to a law with ``observe_wrench_age`` before its compute."""
        s = _Step(force_desired, wrench is not None, self.config.controller != 'position', wrench_age_s)
        self._leader_reference(s, leader_state, override)
        self._force_limit(s, wrench)
        self._fallback_plan(s, q)
        self._command(s, q, qd, wrench)
        self._bookkeeping(s, q)
        return self._output(s, force_desired, override)

    def _leader_reference(
        self, s: _Step, leader_state: tuple[np.ndarray, np.ndarray, np.ndarray] | None, override: bool
    ) -> None:
        """1. X_l, Ẋ_l, Ẍ_l from the leader sample, or (missing, Euler band, non-finite) the last
        synchronized pose at rest, with the F_d used then unless an override sets it."""
        if leader_state is None:
            s.flags |= FLAG['leader_stale']
        else:
            s.leader = self._observe(s, leader_state)
        s.leader_held = s.leader is None
        if not s.leader_held:
            if self._held_streak > self.params.resync_after_periods:
                self.resynchronize()
            self._held_streak = 0
            self._resynchronized(s)
        else:
            self._held_streak += 1
            if self.leader_hold is not None:
                s.leader = LeaderMotion(self.leader_hold.pose.copy(), np.zeros(6), np.zeros(6))
            if self.force_desired_hold is not None and not override:
                s.force_desired = self.force_desired_hold.copy()

    def _resynchronized(self, s: _Step) -> None:
        """During a resynchronization: the blended reference in place of the leader's motion."""
        blend = self.resynchronization
        if blend is None or s.leader is None:
            return
        s.leader = blend.reference(s.leader)
        s.resync = True
        s.flags |= FLAG['resync']
        if blend.done:
            self.resynchronization = None

    def _observe(self, s: _Step, leader_state: tuple[np.ndarray, np.ndarray, np.ndarray]) -> LeaderMotion | None:
        """The leader's motion, or None (flagged) if it is singular, non-finite or in the Euler band."""
        try:
            leader = self.observer.motion(*leader_state)
        except EulerSingularityError:
            s.flags |= FLAG['euler_singularity']
            return None
        if not all_finite(leader.pose, leader.velocity, leader.acceleration):
            s.flags |= FLAG['non_finite']
            return None
        if not self._cos_ok(leader.pose[4]):
            s.flags |= FLAG['euler_singularity']
            return None
        return leader

    def _force_limit(self, s: _Step, wrench: np.ndarray | None) -> None:
        """2. The contact-force limit, with hysteresis (|F| = |f| in any frame, so the sensor reading
        is enough): while backing off, F_d's force part is 0 (laws that use F); |F_d| is clipped to the limit."""
        p = self.params
        if wrench is not None:
            magnitude = math.hypot(*wrench[:3].tolist())
            if magnitude > p.max_contact_force:
                self.backing_off = True
            elif magnitude < p.force_release_ratio * p.max_contact_force:
                self.backing_off = False
        if self.backing_off:
            s.flags |= FLAG['force_limit']
            if s.force_mode:
                s.force_desired = s.force_desired.copy()
                s.force_desired[:3] = 0.0
        norm_fd = math.hypot(*s.force_desired[:3].tolist())
        if norm_fd > p.max_contact_force:
            s.flags |= FLAG['force_limit']
            s.force_desired = s.force_desired.copy()
            s.force_desired[:3] *= p.max_contact_force / norm_fd

    def _fallback_plan(self, s: _Step, q: np.ndarray) -> None:
        """3. What runs: γ raised near a kinematic singularity; with a stale wrench the force axes hold
        their pose at the last wrench; the joint hold if there is no leader pose or never was a wrench."""
        p = self.params
        s.damping = self.config.jacobian_damping
        if p.min_singular_value > 0 and self.near_singular(q):
            s.flags |= FLAG['kinematic_singularity']
            s.damping = max(s.damping, p.min_singular_value**2)
        if not s.wrench_ok:
            s.flags |= FLAG['wrench_stale']
        s.joint_hold = s.leader is None  # no synchronized pose yet
        s.fallback_force_axes = not s.wrench_ok and s.force_mode
        if s.fallback_force_axes and self.force_pose is None:
            s.joint_hold = True  # never had a wrench: nothing to hold the force axes at

    def _command(self, s: _Step, q: np.ndarray, qd: np.ndarray, wrench: np.ndarray | None) -> None:
        """4. The law, or the joint hold where it cannot run or its output is unusable; then the torque limits."""
        if not s.joint_hold:
            self._run_law(s, q, qd, wrench)
        if s.joint_hold or s.result is None:  # (no result without the joint hold: the law ran or raised)
            s.torque = self.joint_hold(q, qd)
            if not all_finite(s.torque):
                s.flags |= FLAG['non_finite']
                s.torque = None
        else:
            s.torque = s.result.torque
        if s.torque is not None:
            s.torque, clipped = saturate(s.torque, self.limits)
            if clipped:
                s.flags |= FLAG['saturated']
                self.saturated += 1

    def _run_law(self, s: _Step, q: np.ndarray, qd: np.ndarray, wrench: np.ndarray | None) -> None:
        """The law on the planned reference; falls back to the joint hold (flagged) when it raises, its
        torque is non-finite or the follower is in the Euler band, and in pure position mode while backing off."""
        try:
            s.result = self._evaluate_law(s, q, qd, wrench)
        except EulerSingularityError:
            s.flags |= FLAG['euler_singularity']
            s.joint_hold = True
        except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError):  # e.g. γ = 0 at a singularity
            s.flags |= FLAG['non_finite']
            s.joint_hold = True
            s.result = None
        else:
            if not all_finite(s.result.torque):
                s.flags |= FLAG['non_finite']
                s.joint_hold = True
            elif not self._cos_ok(s.result.pose[4]):
                s.flags |= FLAG['euler_singularity']
                s.joint_hold = True
            elif self.backing_off and not s.force_mode:
                s.joint_hold = True  # pure position mode: back off to the last configuration under the limit

    def _evaluate_law(self, s: _Step, q: np.ndarray, qd: np.ndarray, wrench: np.ndarray | None) -> HybridOutput:
        leader = s.leader
        assert leader is not None  # the plan holds the joints without a leader pose
        if s.fallback_force_axes:  # position control everywhere; the force axes hold the pose at the last wrench
            force_pose = self.force_pose
            assert force_pose is not None  # the plan holds the joints if there never was a wrench
            s_f = self.config.effective_selection_force.astype(bool)
            reference = LeaderMotion(
                np.where(s_f, force_pose, leader.pose),
                np.where(s_f, 0.0, leader.velocity),
                np.where(s_f, 0.0, leader.acceleration),
            )
            return self._compute(self._law('position', s.damping), q, qd, reference, np.zeros(6), s.force_desired)
        law = self._law(self.config.controller, s.damping)
        observe_age = getattr(law, 'observe_wrench_age', None)
        if observe_age is not None and s.wrench_age_s is not None and s.wrench_ok:
            observe_age(s.wrench_age_s)  # as the headless loop, right before the compute
        return self._compute(
            law,
            q,
            qd,
            leader,
            wrench if s.wrench_ok else np.zeros(6),
            s.force_desired,
            wrench_frame='sensor',
        )

    def _bookkeeping(self, s: _Step, q: np.ndarray) -> None:
        """5. What later steps fall back to (the last synchronized leader pose and F_d, the pose at the
        last wrench, the last safe configuration ``q_safe``) and the counters."""
        if s.result is not None and not s.joint_hold:
            if not s.leader_held:
                self.leader_hold = s.leader
                self.force_desired_hold = np.array(s.force_desired, dtype=float)
            if s.wrench_ok:
                self.force_pose = s.result.pose.copy()
            if not self.backing_off:
                self.q_safe = np.array(q, dtype=float)
        elif self.q_safe is None and not s.flags & _FAULT_FLAGS:
            self.q_safe = np.array(q, dtype=float)  # first step, no data yet: hold where it started
        if s.flags & _FAULT_FLAGS:
            self.faults += 1
        for name in FLAGS:
            if s.flags & FLAG[name]:
                self.flag_steps[name] += 1

    def _output(self, s: _Step, force_desired: np.ndarray, override: bool) -> StepOutput:
        """The step's result: the command, the mode and the errors (NaN where the law did not give the command)."""
        nominal = (
            s.torque is not None
            and not s.joint_hold
            and not s.leader_held
            and not s.resync
            and not s.fallback_force_axes
            and s.force_desired is force_desired
            and s.damping == self.config.jacobian_damping
        )
        if s.torque is None:
            mode = MODE_FAULT
        elif not nominal:
            mode = MODE_SAFE
        elif self.config.controller == 'position':
            mode = MODE_POSITION
        else:
            mode = MODE_OVERRIDE if override else MODE_HYBRID
        if s.result is None or s.joint_hold:
            x_e = xd_e = f_e = force = _NAN6
        else:
            x_e, xd_e = s.result.pose_error, s.result.velocity_error
            f_e, force = (s.result.force_error, s.result.force) if s.wrench_ok else (_NAN6, _NAN6)
        return StepOutput(
            s.torque, mode, s.flags, x_e, xd_e, f_e, force, np.asarray(s.force_desired, dtype=float), nominal
        )
