extends: _ur5_table.yaml
name: ur5_table_line
description: UR5 follows a leader UR5 along a 30 cm straight wiping stroke on a table pressing 15 N down.
initial_pose: [0.45, 0.1, 0.12, 0.0, 0.0, pi]   # 2 cm above the stroke's centre, at rest
leader:
  trajectory:
    type: line
    center: [0.45, 0.1, 0.10]
    direction: [0.0, 1.0, 0.0]
    amplitude: 0.15
    angular_velocity: 0.8
    orientation: [0.0, 0.0, pi]
