"""Robot files: the thesis's DH arm of Appendix A (``config/robot.yaml``), or a URDF arm.

A robot file holds one top-level ``robot:`` mapping. With a ``dh`` key it is the thesis's 6-DOF DH
description (:class:`RobotConfig`); with a ``urdf`` key it is any URDF arm of at least 6 joints
(:class:`arm_sim.urdf_robot.UrdfRobotConfig`). :func:`load_robot_file` reads either.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybrid_common.config import (
    ConfigError,
    as_float,
    as_mapping,
    as_positive,
    as_vector,
    check_keys,
    choice,
    load_yaml,
)

from arm_sim.urdf_robot import UrdfRobotConfig

N_JOINTS = 6


@dataclass(frozen=True)
class DHRow:
    """Standard DH row: A = Rz(theta_offset + q) Tz(d) Tx(a) Rx(alpha)."""

    theta_offset: float
    d: float
    a: float
    alpha: float


@dataclass(frozen=True)
class LinkInertia:
    mass: float
    inertia_diagonal: np.ndarray  # about the COM, link frame [kg m^2]
    com_distance: float  # lc_i: distance from joint i's origin to the COM [m]


@dataclass(frozen=True)
class RobotConfig:
    """Kinematics (DH rows 0..6, row 0 fixed) and dynamics of the 6-DOF arm."""

    base_row: DHRow
    joint_rows: tuple[DHRow, ...]
    links: tuple[LinkInertia, ...]
    gravity: np.ndarray
    com_convention: str
    torque_limits: np.ndarray | None = None

    def __post_init__(self) -> None:
        if len(self.joint_rows) != N_JOINTS or len(self.links) != N_JOINTS:
            raise ConfigError(f'robot: expected {N_JOINTS} joint rows and links')

    @property
    def n_joints(self) -> int:
        return N_JOINTS

    @classmethod
    def from_dict(cls, data: object, key: str = 'robot') -> RobotConfig:
        data = as_mapping(data, key)
        check_keys(data, key, {'dh', 'links', 'gravity'}, {'com_convention', 'torque_limits', 'description'})
        dh = data['dh']
        if not isinstance(dh, list) or len(dh) != N_JOINTS + 1:
            raise ConfigError(f'{key}.dh: expected a list of {N_JOINTS + 1} rows (row 0 is the fixed base transform)')
        rows = []
        for i, row in enumerate(dh):
            rk = f'{key}.dh[{i}]'
            row = as_mapping(row, rk)
            check_keys(row, rk, {'theta', 'd', 'a', 'alpha'})
            rows.append(
                DHRow(
                    as_float(row['theta'], f'{rk}.theta'),
                    as_float(row['d'], f'{rk}.d'),
                    as_float(row['a'], f'{rk}.a'),
                    as_float(row['alpha'], f'{rk}.alpha'),
                )
            )
        links_data = data['links']
        if not isinstance(links_data, list) or len(links_data) != N_JOINTS:
            raise ConfigError(f'{key}.links: expected a list of {N_JOINTS} links')
        links = []
        for i, link in enumerate(links_data):
            lk = f'{key}.links[{i}]'
            link = as_mapping(link, lk)
            check_keys(link, lk, {'mass', 'inertia', 'lc'})
            links.append(
                LinkInertia(
                    as_positive(link['mass'], f'{lk}.mass'),
                    as_vector(link['inertia'], f'{lk}.inertia', 3, positive=True),
                    as_positive(link['lc'], f'{lk}.lc', allow_zero=True),
                )
            )
        limits = data.get('torque_limits')
        torque_limits = None if limits is None else as_vector(limits, f'{key}.torque_limits', N_JOINTS, positive=True)
        convention = choice(
            data.get('com_convention', 'toward_next_origin'), f'{key}.com_convention', ('toward_next_origin',)
        )
        return cls(
            rows[0],
            tuple(rows[1:]),
            tuple(links),
            as_vector(data['gravity'], f'{key}.gravity', 3),
            convention,
            torque_limits,
        )

    @classmethod
    def from_file(cls, path: str | Path) -> RobotConfig:
        data = load_yaml(path)
        if 'robot' not in data:
            raise ConfigError(f'{path}: missing top-level key robot')
        return cls.from_dict(data['robot'])


RobotDescription = RobotConfig | UrdfRobotConfig
"""What a robot file describes: the thesis's DH arm or a URDF arm."""


def robot_joint_names(robot: RobotDescription) -> list[str]:
    """The robot's own joint names (the URDF's; the thesis arm ``joint_1..6``, as its exported URDF): what a
    ros2_control joint_state_broadcaster publishes and a JointGroupEffortController's ``joints`` lists."""
    if isinstance(robot, RobotConfig):
        return [f'joint_{i}' for i in range(1, N_JOINTS + 1)]
    return list(robot.joint_names)


def graph_joint_names(robot: RobotDescription, prefix: str, arm: str) -> list[str]:
    """Joint names on the graph (JointState ``name``): the thesis arm ``<prefix>1..6`` ('' = '<arm>_joint_'),
    a URDF arm ``<prefix><URDF joint name>`` ('' = '<arm>_'), so a leader and a follower never share names."""
    if isinstance(robot, RobotConfig):
        return [f'{prefix or arm + "_joint_"}{i}' for i in range(1, N_JOINTS + 1)]
    return [f'{prefix or arm + "_"}{name}' for name in robot.joint_names]


def load_robot_file(path: str | Path) -> RobotDescription:
    """The robot of a robot file: DH (``robot.dh``) or URDF (``robot.urdf``, resolved relative to the file)."""
    data = load_yaml(path)
    if 'robot' not in data:
        raise ConfigError(f'{path}: missing top-level key robot')
    robot = as_mapping(data['robot'], 'robot')
    if 'urdf' in robot:
        return UrdfRobotConfig.from_dict(robot, Path(path).parent)
    return RobotConfig.from_dict(robot)


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Homogeneous A = Rz(theta) Tz(d) Tx(a) Rx(alpha) (standard DH)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_forward_kinematics(config: RobotConfig, q: np.ndarray) -> list[np.ndarray]:
    """Plain-numpy DH product: the world transforms of frames 0..6 (frame i = after row i).

    Independent of pinocchio; used to check the pinocchio model.
    """
    b = config.base_row
    frames = [dh_transform(b.theta_offset, b.d, b.a, b.alpha)]
    for row, qi in zip(config.joint_rows, q, strict=True):
        frames.append(frames[-1] @ dh_transform(row.theta_offset + qi, row.d, row.a, row.alpha))
    return frames
