extends: _panda_table.yaml
name: panda_table_circle
description: Panda follows a leader Panda around a 10 cm circle on a table (0.9 rad/s) pressing 15 N down.
initial_pose: [0.6, 0.0, 0.22, 0.0, 0.0, pi]   # 2 cm above the circle's start, at rest
leader:
  trajectory:
    type: circle
    center: [0.5, 0.0, 0.20]
    radius: 0.1
    angular_velocity: 0.9
    plane: xy
    orientation: [0.0, 0.0, pi]
