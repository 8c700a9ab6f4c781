"""The leader's own tracking controller: task-space computed torque on X_d(t).

τ_l = C q̇ + g + M J_a^-1 (Ẍ_d + K_d Ẋ_e + K_p X_e - J̇_a q̇)   (the thesis's 4.29 with S_p = I)

A redundant leader (n > 6 joints) adds the dynamically consistent null-space posture term
:func:`arm_sim.task_space.nullspace_torque` toward its robot's rest posture (default gains).

The leader knows nothing of the followers (thesis 2.2.1); its gains are its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from arm_sim.model import ArmModel
from arm_sim.robot_config import RobotDescription
from arm_sim.task_space import (
    JACOBIAN_DAMPING,
    BaseFrameTrajectory,
    NullspaceGains,
    NullspacePosture,
    inverse_dynamics_torque,
    nullspace_from_dict,
    pose_error,
    task_state,
)
from arm_sim.trajectory import Trajectory
from arm_sim.world import load_world
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys


@dataclass(frozen=True)
class TrackingGains:
    K_p: np.ndarray
    K_d: np.ndarray
    jacobian_damping: float = JACOBIAN_DAMPING
    nullspace: NullspaceGains = field(default_factory=NullspaceGains)  # redundant leaders (n > 6) only

    @classmethod
    def from_dict(cls, data: object, key: str = 'leader.gains') -> TrackingGains:
        data = as_mapping(data, key)
        check_keys(data, key, {'K_p', 'K_d'}, {'jacobian_damping', 'nullspace'})
        return cls(
            as_vector(data['K_p'], f'{key}.K_p', 6, positive=True),
            as_vector(data['K_d'], f'{key}.K_d', 6, positive=True),
            as_positive(data.get('jacobian_damping', JACOBIAN_DAMPING), f'{key}.jacobian_damping', allow_zero=True),
            nullspace_from_dict(data.get('nullspace', {}), f'{key}.nullspace'),
        )


class TrackingController:
    """Computes the leader's joint torque from its measured state and the time."""

    def __init__(self, model: ArmModel, trajectory: Trajectory, gains: TrackingGains) -> None:
        self.model = model
        self.data = model.new_data()
        self.trajectory = trajectory
        self.gains = gains
        self._euler: np.ndarray | None = None
        posture = NullspacePosture(
            gains.nullspace, model.rest_posture, model.n_joints, gains.jacobian_damping, 'leader.gains.nullspace'
        )
        self.posture = posture if model.n_joints > 6 else None

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        terms = self.model.terms(self.data, q, qd)
        state = task_state(terms, qd, self._euler)
        self._euler = state.pose[3:]
        x_d, xd_d, xdd_d = self.trajectory.sample(t)
        u = xdd_d + self.gains.K_d * (xd_d - state.velocity) + self.gains.K_p * pose_error(x_d, state.pose)
        tau = inverse_dynamics_torque(terms, state, u, self.gains.jacobian_damping)
        if self.posture is not None:
            tau = tau + self.posture.torque(terms.mass_matrix, terms.jacobian, q, qd)
        return tau


@dataclass(frozen=True)
class LeaderSetup:
    """What the leader controller reads from a scenario file: the arm, the period, X_d(t), its gains."""

    robot: RobotDescription
    control_period: float
    trajectory: Trajectory
    gains: TrackingGains


def load_leader_setup(name_or_path: str | Path) -> LeaderSetup:
    """The leader's part of a scenario file (no dependency on the follower package)."""
    world, source = load_world(name_or_path)
    try:
        leader = as_mapping(source.get('leader'), 'leader')
        gains = TrackingGains.from_dict(leader.get('gains'), 'leader.gains')
    except ConfigError as exc:
        raise ConfigError(f'{Path(str(name_or_path)).name}: {exc}') from None
    start = world.leader_start
    trajectory = BaseFrameTrajectory(start.trajectory, start.transform)  # X_d(t) in the leader's own base
    return LeaderSetup(world.leader_robot, world.control_period, trajectory, gains)
