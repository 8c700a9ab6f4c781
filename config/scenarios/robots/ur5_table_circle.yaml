extends: _ur5_table.yaml
name: ur5_table_circle
description: UR5 follows a leader UR5 around a 10 cm circle on a table (0.9 rad/s) pressing 15 N down.
initial_pose: [0.55, 0.1, 0.12, 0.0, 0.0, pi]   # 2 cm above the circle's start, at rest
leader:
  trajectory:
    type: circle
    center: [0.45, 0.1, 0.10]
    radius: 0.1
    angular_velocity: 0.9
    plane: xy
    orientation: [0.0, 0.0, pi]     # tool z down
