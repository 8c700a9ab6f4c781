"""The MuJoCo plant: an arm simulated by MuJoCo, with the interface of :class:`arm_sim.plant.ArmPlant`.

The model (built by :mod:`arm_sim.mujoco_model` from the arm's URDF) holds the arm, a massless tool with the wrist
force/torque sensor and a sphere at the tool point, and the wall as a MuJoCo plane. A control torque is held in
``qfrc_applied`` for one control period (zero-order hold, as the builtin plant), made of ``round(T / timestep)``
MuJoCo steps of MuJoCo's integrator; the contact is MuJoCo's own soft contact (``solref``, ``solimp``, friction).

State queries (:meth:`MujocoPlant.measured_acceleration`, the wrenches, :meth:`MujocoPlant.contact_equivalent`) run
``mj_forward`` at the current state under the held torque, once per state. ``mj_forward`` writes nothing the next
``mj_step`` reads (the solver's warm start is written by the integrator only), so querying never changes a trajectory.

Joint limits (:mod:`arm_sim.limits`): effort -> the held torque is clipped; velocity -> ``qvel`` is clipped after each
MuJoCo step; position -> MuJoCo's soft joint-range constraint (the law below, with the joint's default solref/solimp
and ``dof_invweight0``: a joint pushed into its bound passes it by force / K_eq). :attr:`MujocoPlant.limit_counts`
counts the control periods on which each acted (``joints[kind]``: the same per joint).

Equivalent wall stiffness and damping. MuJoCo's constraint force of a contact row obeys (MuJoCo documentation,
"Computation" and "Solver parameters"; ``mj_makeImpedance`` and ``mj_referenceConstraint`` in its source)

    f = (a_ref - J q̈) / R,   a_ref = -B v - K d(r) r,

with r the contact distance (-δ), v its rate, d(r) the impedance of ``solimp``, K and B from ``solref`` (standard:
K = 1/(d_width² τ² ζ²), B = 2/(d_width τ); direct: K = -solref[0]/d_width², B = -solref[1]/d_width) and the
regulariser R = (1 - d)/d · A, A MuJoCo's approximation of the contact's inverse mass (``efc_diagApprox``, built from
the model constant ``body_invweight0``, not from the current configuration). Where the contact point does not
accelerate (J q̈ = 0: static pressing) the normal force is f_n = K_eq δ + B_eq δ̇ with K_eq = Σ K d / R and
B_eq = Σ B / R over the contact's rows (one row frictionless or elliptic; the 2(condim - 1) edges of a pyramid, whose
R MuJoCo scales by 2 μ²). :func:`predict_contact_equivalent` evaluates that before a run from ``solref``, ``solimp``
and the effective mass 1/A; :meth:`MujocoPlant.contact_equivalent` reads it from the solver's rows.

MuJoCo's warnings go to the ``arm_sim.mujoco_plant`` logger: by default MuJoCo prints them and appends them to
``MUJOCO_LOG.TXT`` in the working directory; importing this module installs a handler (process-wide, only when no
other handler is set) that logs them instead. The plant turns the divergence warnings into PlantDivergedError.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from hybrid_common.validation import all_finite

from arm_sim.contact import WallConfig
from arm_sim.limits import LIMIT_KINDS, JointLimits, LimitCounts
from arm_sim.mujoco_config import DEFAULT_CONFIG, MujocoConfig
from arm_sim.mujoco_model import MujocoArmModel, MujocoArmSpec, build_model
from arm_sim.plant import PlantDivergedError

MIN_IMPEDANCE, MAX_IMPEDANCE = 0.0001, 0.9999
"""MuJoCo's clamp of the impedance d (mjMINIMP, mjMAXIMP)."""
MJ_MINVAL = 1e-15
"""MuJoCo's mjMINVAL: a ``solimp`` width at or below it means a flat impedance."""
DEFAULT_IMPRATIO = float(mujoco.MjOption().impratio)
"""MuJoCo's ratio of frictional to normal impedance (``option.impratio``); the plant keeps MuJoCo's default, 1."""
DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)
"""MuJoCo's warnings of a state it found non-finite or huge (it then resets the state silently; the plant raises)."""
LOGGER = logging.getLogger(__name__)
"""Where MuJoCo's own warnings go (see the module docstring)."""


def _log_mujoco_warning(message: str) -> None:
    LOGGER.warning('MuJoCo: %s', message)


if mujoco.get_mju_user_warning() is None:  # instead of MuJoCo's print + MUJOCO_LOG.TXT in the working directory
    mujoco.set_mju_user_warning(_log_mujoco_warning)

CONTACT_ROWS = (
    mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS,
    mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL,
    mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC,
)
"""The kinds of MuJoCo solver row (``efc_type``) that belong to a contact."""


@dataclass(frozen=True)
class ContactEquivalent:
    """Equivalent linear normal spring-damper of a MuJoCo contact at one state (see the module docstring)."""

    stiffness: float  # K_eq [N/m]
    damping: float  # B_eq [N s/m]
    penetration: float  # δ = n·p - offset of the tool point [m]


def impedance(solimp: tuple[float, ...], distance: float) -> float:
    """MuJoCo's impedance d(r) of ``solimp`` at constraint distance r (negative in penetration), clamped."""
    d0, d_width = (min(MAX_IMPEDANCE, max(MIN_IMPEDANCE, v)) for v in solimp[:2])
    width, midpoint, power = max(0.0, solimp[2]), min(MAX_IMPEDANCE, max(MIN_IMPEDANCE, solimp[3])), max(1.0, solimp[4])
    if d0 == d_width or width <= MJ_MINVAL:
        return 0.5 * (d0 + d_width)
    x = abs(distance) / width
    if x >= 1 or x <= 0:
        return d_width if x >= 1 else d0
    if power == 1:
        y = x
    elif x <= midpoint:
        y = x**power / midpoint ** (power - 1)
    else:
        y = 1 - (1 - x) ** power / (1 - midpoint) ** (power - 1)
    return d0 + y * (d_width - d0)


def solref_gains(solref: tuple[float, float], solimp: tuple[float, ...], timestep: float) -> tuple[float, float]:
    """(K, B) of MuJoCo's reference acceleration for ``solref`` (its ``efc_KBIP[0:2]``)."""
    d_width = min(MAX_IMPEDANCE, max(MIN_IMPEDANCE, solimp[1]))
    if solref[0] > 0:
        timeconst = max(solref[0], 2 * timestep)  # MuJoCo's integrator safety (refsafe)
        return 1 / (d_width**2 * timeconst**2 * solref[1] ** 2), 2 / (d_width * timeconst)
    return -solref[0] / d_width**2, -solref[1] / d_width


def predict_contact_equivalent(
    config: MujocoConfig, effective_mass: float, penetration: float | None = None, timestep: float | None = None
) -> ContactEquivalent:
    """K_eq, B_eq of the tool/wall contact before a run (module docstring).

    ``effective_mass`` is 1/A, MuJoCo's inverse-mass approximation of the contact (the tool body's
    ``body_invweight0``: :attr:`MujocoPlant.contact_mass`). ``penetration`` None: beyond ``solimp``'s width
    (d = d_width, the stiffest). ``timestep`` defaults to the config's.
    """
    if not effective_mass > 0:
        raise ValueError(f'effective_mass: expected a positive mass, got {effective_mass}')
    dt = config.timestep if timestep is None else timestep
    k, b = solref_gains(config.solref, config.solimp, dt)
    d = impedance(config.solimp, math.inf if penetration is None else -penetration)
    inverse_mass = 1.0 / effective_mass
    mu = config.friction
    if mu == 0 or config.cone == 'elliptic':
        regulariser, rows = (1 - d) / d * inverse_mass, 1
    else:  # pyramid of condim 3: A = (1 + μ²)/m, R0 = (1 - d)/d A, every edge R = 2 μ_reg² R0 (mj_makeImpedance)
        r0 = (1 - d) / d * inverse_mass * (1 + mu * mu)
        mu_reg = mu * math.sqrt(1 / DEFAULT_IMPRATIO)
        regulariser, rows = 2 * mu_reg * mu_reg * r0, 4
    depth = 0.0 if penetration is None else penetration
    return ContactEquivalent(rows * k * d / regulariser, rows * b / regulariser, depth)


def contact_equivalent_of_rows(data: mujoco.MjData, rows: np.ndarray, elliptic: bool) -> tuple[float, float]:
    """(Σ K d / R, Σ B / R) over a constraint's solver rows (only the normal row of an elliptic contact)."""
    if elliptic:
        rows = rows[:1]
    kbip, r = data.efc_KBIP[rows], data.efc_R[rows]
    return float(np.sum(kbip[:, 0] * kbip[:, 2] / r)), float(np.sum(kbip[:, 1] / r))


class MujocoPlant:
    """One arm simulated by MuJoCo (optionally touching a wall), advanced one control period at a time."""

    def __init__(
        self,
        arm: MujocoArmSpec,
        q0: np.ndarray,
        qd0: np.ndarray | None = None,
        wall: WallConfig | None = None,
        config: MujocoConfig = DEFAULT_CONFIG,
    ) -> None:
        self.arm, self.wall, self.config = arm, wall, config
        self.built: MujocoArmModel = build_model(arm, wall, config)
        self.model = self.built.model
        self.data = mujoco.MjData(self.model)
        n = len(arm.joint_names)
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(n) if qd0 is None else np.array(qd0, dtype=float)
        if self.q.shape != (n,) or self.qd.shape != (n,):
            raise ValueError(f'plant: q0 and qd0 must have {n} entries')
        self._q_index, self._v_index = self.built.qpos_index, self.built.dof_index
        self.limits = arm.limits if arm.limits is not None else JointLimits.unlimited(n)
        self._effort = self.limits.torque_limits()
        self._state_limits = self.limits.has_position or self.limits.has_velocity
        self._velocity: np.ndarray | None = None
        if self.limits.has_velocity:  # in MuJoCo's dof order; uncontrolled dofs (none after locking) unbounded
            self._velocity = np.full(self.model.nv, np.inf)
            self._velocity[self._v_index] = self.limits.velocity
        self._joint_of = np.full(self.model.njnt, -1)  # MuJoCo joint id -> index in q
        for i, name in enumerate(arm.joint_names):
            self._joint_of[self.model.joint(name).id] = i
        self.limit_counts = LimitCounts(joints={kind: np.zeros(n, dtype=int) for kind in LIMIT_KINDS})
        self.data.qpos[self._q_index] = self.q
        self.data.qvel[self._v_index] = self.qd
        mujoco.mj_forward(self.model, self.data)
        # Torque held before the first command: the gravity/Coriolis hold (q̈ = 0, no contact): τ = c + g - passive.
        hold = self.data.qfrc_bias - self.data.qfrc_passive
        self.tau = hold[self._v_index].copy()
        self.data.qfrc_applied[self._v_index] = self.tau
        self._current = False  # whether mj_forward has run at this state under this torque
        self._warning_index = [int(w) for w in DIVERGENCE_WARNINGS]
        self._warnings = self.data.warning.number[self._warning_index].tolist()  # MuJoCo never lowers these counts

    # --- stepping ----------------------------------------------------------------------------
    def step(self, tau: np.ndarray, period: float, substeps: int | None = None) -> None:
        """Hold ``tau`` for ``period`` (round(period / timestep) MuJoCo steps, at least one, of equal length).

        ``substeps`` is the builtin plant's and is ignored. Raises PlantDivergedError on a non-finite state or a
        MuJoCo warning of a bad position, velocity or acceleration.
        """
        tau = np.asarray(tau, dtype=float)
        if self._effort is not None:
            over = np.abs(tau) > self._effort
            if over.any():
                tau = np.clip(tau, -self._effort, self._effort)
                self.limit_counts.torque += 1
                self.limit_counts.joints['torque'] += over
        self.tau = tau
        model, data = self.model, self.data
        timestep = self.config.timestep
        n = max(1, round(period / timestep))
        uneven = not math.isclose(n * timestep, period, rel_tol=1e-9)
        if uneven:
            model.opt.timestep = period / n
        start = data.time
        data.qfrc_applied[self._v_index] = tau
        if self._state_limits:
            self._steps_with_limits(n)
        else:
            mj_step = mujoco.mj_step
            for _ in range(n):
                mj_step(model, data)
        if uneven:
            model.opt.timestep = timestep
        self._current = False
        self.q, self.qd = data.qpos[self._q_index], data.qvel[self._v_index]  # fancy indexing: fresh arrays
        self._check_divergence(start)

    def _steps_with_limits(self, n: int) -> None:
        """``n`` MuJoCo steps, clipping q̇ after each and noting the joints whose limit constraint acted."""
        model, data, velocity = self.model, self.data, self._velocity
        position_hits = np.zeros(len(self.tau), dtype=bool)
        velocity_hits = np.zeros(model.nv, dtype=bool)
        limit_row = mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT
        for _ in range(n):
            mujoco.mj_step(model, data)
            if data.nl:  # limit rows of this step's solve (at the state before its integration)
                rows = data.efc_type[: data.nefc] == limit_row
                index = self._joint_of[data.efc_id[: data.nefc][rows]]
                position_hits[index[index >= 0]] = True
            if velocity is not None:
                over = np.abs(data.qvel) > velocity
                if over.any():
                    velocity_hits |= over
                    np.clip(data.qvel, -velocity, velocity, out=data.qvel)
        counts = self.limit_counts
        if position_hits.any():
            counts.position += 1
            counts.joints['position'] += position_hits
        if velocity_hits.any():
            counts.velocity += 1
            counts.joints['velocity'] += velocity_hits[self._v_index]

    def _check_divergence(self, start: float) -> None:
        numbers = self.data.warning.number[self._warning_index].tolist()
        if numbers != self._warnings:
            kind = next(w for w, a, b in zip(DIVERGENCE_WARNINGS, numbers, self._warnings, strict=True) if a != b)
            raise PlantDivergedError(
                f'MuJoCo reported {kind.name} in the control period from t = {start:.6g} s (it reset the state)'
            )
        if not all_finite(self.q, self.qd):
            raise PlantDivergedError('plant state became non-finite')

    def _forward(self) -> mujoco.MjData:
        if not self._current:
            mujoco.mj_forward(self.model, self.data)
            self._current = True
        return self.data

    # --- state queries -----------------------------------------------------------------------
    def measured_acceleration(self) -> np.ndarray:
        """q̈ at the current state under the held torque, contact included (what an accelerometer reads)."""
        return self._forward().qacc[self._v_index].copy()

    def site_pose(self, site: int) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of a site of the model in the world frame, at the current state."""
        data = self._forward()
        return data.site_xmat[site].reshape(3, 3).copy(), data.site_xpos[site].copy()

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the tool frame (world)."""
        return self.site_pose(self.built.tool_site)

    def sensor_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the sensor frame (world)."""
        return self.site_pose(self.built.sensor_site)

    def sensor_wrench(self) -> np.ndarray:
        """[f; m] the environment exerts on the sensor, sensor frame, moment about the sensor origin.

        MuJoCo's ``force``/``torque`` sensors give the wrench the parent (the arm) exerts on the child subtree (the
        massless tool), i.e. what the tool passes on to the wall; the sensor's reading is its opposite.
        """
        data = self._forward()
        force, torque = self.built.force_adr, self.built.torque_adr
        return -np.concatenate([data.sensordata[force : force + 3], data.sensordata[torque : torque + 3]])

    def _contacts(self) -> list[int]:
        """Indices in ``data.contact`` of the tool/wall contacts at the current state."""
        data = self._forward()
        pair = {self.built.tool_geom, self.built.wall_geom}
        return [i for i in range(data.ncon) if set(data.contact.geom[i]) == pair]

    def contact_wrench(self) -> np.ndarray:
        """F the tool applies to the wall, world frame, moment about the tool point (the project's F)."""
        out = np.zeros(6)
        contacts = self._contacts()
        if not contacts:
            return out
        data = self.data
        tool_point = data.site_xpos[self.built.tool_site]
        local = np.zeros(6)
        for i in contacts:
            contact = data.contact[i]
            mujoco.mj_contactForce(self.model, data, i, local)
            frame = contact.frame.reshape(3, 3)  # rows: normal (geom[0] -> geom[1]), two tangents
            # mj_contactForce: the force geom[0] exerts on geom[1], in the contact frame.
            sign = 1.0 if contact.geom[1] == self.built.wall_geom else -1.0
            force, torque = sign * frame.T @ local[:3], sign * frame.T @ local[3:]
            out[:3] += force
            out[3:] += np.cross(contact.pos - tool_point, force) + torque
        return out

    def contact_equivalent(self) -> ContactEquivalent | None:
        """K_eq, B_eq of the active tool/wall contact from MuJoCo's solver rows, None without contact."""
        contacts = self._contacts()
        if not contacts:
            return None
        data = self.data
        kinds = np.isin(data.efc_type[: data.nefc], CONTACT_ROWS)
        ids = data.efc_id[: data.nefc]
        stiffness = damping = 0.0
        for i in contacts:
            rows = np.flatnonzero(kinds & (ids == i))
            k, b = contact_equivalent_of_rows(data, rows, self.config.cone == 'elliptic')
            stiffness, damping = stiffness + k, damping + b
        penetration = -min(float(data.contact.dist[i]) for i in contacts)
        return ContactEquivalent(stiffness, damping, penetration)

    @property
    def contact_mass(self) -> float:
        """1/A: the effective mass MuJoCo's contact regulariser uses (the tool body's ``body_invweight0``) [kg]."""
        return 1.0 / float(self.model.body_invweight0[self.built.tool_body, 0])

    def predicted_contact_equivalent(self, penetration: float | None = None) -> ContactEquivalent:
        """:func:`predict_contact_equivalent` for this plant's contact mass and config."""
        return predict_contact_equivalent(self.config, self.contact_mass, penetration)
