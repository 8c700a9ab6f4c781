"""The simulated arm: RK4 integration of M q̈ + C q̇ + g + J^T F = τ (2.3).

The control torque is held constant over one control period (zero-order hold) and the period
is split into ``substeps`` RK4 steps; the wall contact is evaluated at every RK4 stage.

Joint limits (:mod:`arm_sim.limits`; a URDF arm's, none for the thesis arm): the held torque is
clipped to the effort limits, and after every RK4 sub-step the speed limits and end stops act;
:attr:`ArmPlant.limit_counts` counts the control periods on which each acted.

``plant.engine`` selects the simulator: ``builtin`` (this module) or ``mujoco``
(:class:`arm_sim.mujoco_plant.MujocoPlant`, MuJoCo's own integrators and contact).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from hybrid_common.config import ConfigError, as_int, as_mapping, check_keys, choice
from hybrid_common.validation import all_finite

from arm_sim.contact import Wall, WallConfig
from arm_sim.limits import LimitCounts, enforce_state_limits
from arm_sim.model import LWA, ArmModel

INTEGRATORS = ('rk4',)
ENGINES = ('builtin', 'mujoco')
"""``plant.engine``: our RK4 plant of (2.3) with the contact models of :mod:`arm_sim.contact`, or MuJoCo."""


def saturate(torque: np.ndarray, limits: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """Clip to ±limits (the robot's torque_limits); report whether any joint was clipped."""
    if limits is None:
        return torque, False
    if not (np.abs(torque) > limits).any():  # the usual case: nothing to clip, no copy
        return torque, False
    return np.clip(torque, -limits, limits), True


class PlantDivergedError(ArithmeticError):
    """The simulated state became non-finite (an unstable closed loop or a bad torque)."""


@dataclass(frozen=True)
class PlantConfig:
    """``plant``: the builtin RK4 plant's sub-steps, or ``engine: mujoco`` with its ``mujoco`` section."""

    substeps: int = 2
    integrator: str = 'rk4'
    engine: str = 'builtin'
    mujoco: dict[str, Any] | None = None  # plant.mujoco, parsed by arm_sim.mujoco_plant.MujocoConfig.from_dict

    def __post_init__(self) -> None:
        if self.substeps < 1:
            raise ConfigError(f'plant.substeps: expected an integer >= 1, got {self.substeps}')
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f'plant.integrator: expected one of {list(INTEGRATORS)}, got {self.integrator!r}')
        if self.engine not in ENGINES:
            raise ConfigError(f'plant.engine: expected one of {list(ENGINES)}, got {self.engine!r}')

    @classmethod
    def from_dict(cls, data: object, key: str = 'plant') -> PlantConfig:
        data = as_mapping(data, key)
        check_keys(data, key, set(), {'substeps', 'integrator', 'engine', 'mujoco'})
        engine = choice(data.get('engine', 'builtin'), f'{key}.engine', ENGINES)
        mujoco = None
        if engine == 'mujoco' or 'mujoco' in data:
            from arm_sim.mujoco_plant import MujocoConfig  # MuJoCo is imported only when a scenario uses it

            mujoco = dict(as_mapping(data.get('mujoco', {}), f'{key}.mujoco'))
            MujocoConfig.from_dict(mujoco, f'{key}.mujoco')  # validated at load
        return cls(
            as_int(data.get('substeps', 2), f'{key}.substeps', 1),
            choice(data.get('integrator', 'rk4'), f'{key}.integrator', INTEGRATORS),
            engine,
            mujoco,
        )


class ArmPlant:
    """One simulated arm (optionally touching a wall), advanced one control period at a time."""

    def __init__(
        self,
        model: ArmModel,
        q0: np.ndarray,
        qd0: np.ndarray | None = None,
        wall: Wall | None = None,
        config: PlantConfig = PlantConfig(),
    ) -> None:
        self.arm = model
        self.data = model.new_data()
        self._pin_model = model.model  # the per-stage pinocchio calls of :meth:`_acceleration`
        self._flange = model.flange_frame_id
        self._n = model.n_joints
        self._touching = False  # the last stage was in contact (which pass :meth:`_acceleration` starts with)
        self.wall = wall
        self.config = config
        n = model.n_joints
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(n) if qd0 is None else np.array(qd0, dtype=float)
        if self.q.shape != (n,) or self.qd.shape != (n,):
            raise ValueError(f'plant: q0 and qd0 must have {n} entries')
        self.limits = model.limits
        self._state_limits = self.limits.has_position or self.limits.has_velocity
        self._torque_limits = self.limits.torque_limits()
        self.limit_counts = LimitCounts()
        # Torque held before the first command: the gravity/Coriolis hold (q̈ = 0 at start).
        self.tau = model.inverse_dynamics(self.data, self.q, self.qd, np.zeros(n))

    def contact_wrench(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """F applied by the flange to the wall (world), zero without a wall or out of range."""
        if self.wall is None:
            return np.zeros(6)
        p, v = self.arm.flange_point_state(self.data, q, qd)
        if not self.wall.in_range(p):
            return np.zeros(6)
        return self.wall.wrench(p, v)

    def acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ from (2.3), M q̈ + C q̇ + g + J^T F = τ, with the contact wrench of this state."""
        return self._acceleration(q, qd, tau).copy()

    def _acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """:meth:`acceleration`, as the view of this plant's pinocchio data that the next call overwrites.

        The integrator's per-stage call (8 per control period), with the arithmetic of
        :meth:`contact_wrench`, ``ArmModel.jacobian`` and ``ArmModel.forward_dynamics`` and less Python:
        no copies (the flange state and J are used at once), the flange velocity only where the force
        depends on it, J before the flange placement while the arm touches (one kinematics pass: J's
        places the joints exactly as forward kinematics does), and for a frictionless axis-aligned wall
        (F = ±f_n e_axis, moments zero) J^T F as the one row J[axis] f_n ±1: the other products of the
        sum are zeros, so the value is the same whatever order the matrix product sums in (J finite)."""
        model, data, fid = self._pin_model, self.data, self._flange
        wall = self.wall
        if wall is not None:
            velocity = jac = None
            if wall.needs_velocity:
                pin.forwardKinematics(model, data, q, qd)
                velocity = pin.getFrameVelocity(model, data, fid, LWA).linear
            elif self._touching:  # in contact at the previous stage: J at once (its pass places the joints as FK)
                jac = pin.computeFrameJacobian(model, data, q, fid, LWA)
            else:
                pin.forwardKinematics(model, data, q)  # the same placements as with q̇
            position = pin.updateFramePlacement(model, data, fid).translation
            fn = wall.normal_force_in_range(position, velocity)
            self._touching = fn != 0.0
            if fn != 0.0:
                if jac is None:
                    jac = pin.computeFrameJacobian(model, data, q, fid, LWA)
                if wall.axis is not None and not wall.needs_velocity:
                    tau = tau - jac[wall.axis] * (fn * wall.sign)
                else:
                    tau = tau - jac.T @ wall.wrench_of(fn, velocity)
        return pin.aba(model, data, q, qd, tau)

    def _derivative(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """ẋ = [q̇; q̈] of the state x = [q; q̇] under ``tau`` (2.3)."""
        n = self._n
        return np.concatenate((x[n:], self._acceleration(x[:n], x[n:], tau)))

    def measured_acceleration(self) -> np.ndarray:
        """q̈ at the current state under the torque being applied (what an accelerometer reads)."""
        return self.acceleration(self.q, self.qd, self.tau)

    def step(self, tau: np.ndarray, period: float, substeps: int | None = None) -> None:
        """Advance by ``period`` with ``tau`` held (RK4 in ``substeps`` sub-steps, default the config's).

        RK4 on the stacked state x = [q; q̇], ẋ = [q̇; q̈]: element by element the same operations in
        the same order as the same scheme written for q and q̇ apart (k_2's q-part is q + h/2 q̇, its
        q̇-part q̇ + h/2 q̈_1, ...), with half the array operations."""
        tau = np.asarray(tau, dtype=float)
        if self._torque_limits is not None:
            tau, clipped = saturate(tau, self._torque_limits)
            self.limit_counts.torque += clipped
        self.tau = tau
        substeps = self.config.substeps if substeps is None else substeps
        h = period / substeps
        half, sixth = 0.5 * h, h / 6.0  # the scalar factors, as Python evaluates 0.5 * h * x and (h / 6.0) * x
        n, f = self._n, self._derivative
        x = np.concatenate((self.q, self.qd))
        position_hit = velocity_hit = False
        for _ in range(substeps):
            k1 = f(x, tau)
            k2 = f(x + half * k1, tau)
            k3 = f(x + half * k2, tau)
            k4 = f(x + h * k3, tau)
            x = x + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if self._state_limits:
                q, qd, hit_p, hit_v = enforce_state_limits(self.limits, x[:n], x[n:])
                if hit_p or hit_v:
                    x = np.concatenate((q, qd))
                position_hit, velocity_hit = position_hit or hit_p, velocity_hit or hit_v
        self.limit_counts.position += position_hit
        self.limit_counts.velocity += velocity_hit
        q, qd = x[:n], x[n:]
        if not all_finite(x):
            raise PlantDivergedError('plant state became non-finite')
        self.q, self.qd = q, qd


def make_plant(
    model: ArmModel,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    wall: WallConfig | None = None,
    config: PlantConfig = PlantConfig(),
) -> ArmPlant:
    """The plant of ``config.engine``: :class:`ArmPlant`, or MuJoCo's (:func:`arm_sim.mujoco_arm.mujoco_plant`).

    Both have the same interface (``q``, ``qd``, ``tau``, ``step``, ``measured_acceleration``,
    ``limit_counts``); the MuJoCo plant also reads its own F/T sensor (``sensor_wrench``)."""
    if config.engine == 'mujoco':
        from arm_sim.mujoco_arm import mujoco_plant  # MuJoCo is imported only when a scenario uses it

        return mujoco_plant(model, q0, qd0, wall, config)  # type: ignore[return-value]
    return ArmPlant(model, q0, qd0, None if wall is None else Wall(wall), config)
