"""Export the DH model as URDF so real ROS tools (robot_state_publisher, RViz) can show the arm.

python -m arm_sim.urdf config/robot.yaml --prefix follower_ -o config/hybrid_arm.urdf
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from arm_sim.model import com_offsets, row_placement
from arm_sim.robot_config import N_JOINTS, RobotConfig


def _origin(se3: pin.SE3) -> str:
    xyz = ' '.join(f'{v:.12g}' for v in se3.translation)
    rpy = ' '.join(f'{v:.12g}' for v in pin.rpy.matrixToRpy(se3.rotation))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def to_urdf(config: RobotConfig, prefix: str = '', name: str = 'hybrid_arm') -> str:
    """URDF text: links ``{prefix}link_0..6``, revolute joints ``{prefix}joint_1..6``, frame ``{prefix}flange``."""
    placements = [row_placement(r) for r in config.joint_rows]
    coms = com_offsets(config)
    limits = config.torque_limits if config.torque_limits is not None else np.full(N_JOINTS, 1e4)
    lines = ['<?xml version="1.0"?>', f'<robot name="{name}">', f'  <link name="{prefix}link_0"/>']
    for i in range(N_JOINTS):
        link = config.links[i]
        ixx, iyy, izz = link.inertia_diagonal
        com = ' '.join(f'{v:.12g}' for v in coms[i])
        lines += [
            f'  <link name="{prefix}link_{i + 1}">',
            '    <inertial>',
            f'      <origin xyz="{com}" rpy="0 0 0"/>',
            f'      <mass value="{link.mass:.12g}"/>',
            f'      <inertia ixx="{ixx:.12g}" ixy="0" ixz="0" iyy="{iyy:.12g}" iyz="0" izz="{izz:.12g}"/>',
            '    </inertial>',
            '  </link>',
            f'  <joint name="{prefix}joint_{i + 1}" type="revolute">',
            f'    <parent link="{prefix}link_{i}"/>',
            f'    <child link="{prefix}link_{i + 1}"/>',
            f'    {_origin(row_placement(config.base_row) if i == 0 else placements[i - 1])}',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="-6.283185307" upper="6.283185307" effort="{limits[i]:.6g}" velocity="10"/>',
            '  </joint>',
        ]
    lines += [
        f'  <link name="{prefix}flange"/>',
        f'  <joint name="{prefix}flange_joint" type="fixed">',
        f'    <parent link="{prefix}link_{N_JOINTS}"/>',
        f'    <child link="{prefix}flange"/>',
        f'    {_origin(placements[-1])}',
        '  </joint>',
        '</robot>',
    ]
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description='Export the DH arm model of a robot.yaml as URDF.')
    p.add_argument('robot_yaml', type=Path)
    p.add_argument('--prefix', default='', help="link/joint name prefix, e.g. 'follower_'")
    p.add_argument('-o', '--output', type=Path, help='output file (default: stdout)')
    args = p.parse_args(argv)
    text = to_urdf(RobotConfig.from_file(args.robot_yaml), args.prefix)
    if args.output:
        args.output.write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
