extends: _panda_table.yaml
name: panda_follows_ur5
description: >-
  Different arms: a Panda follows a leader UR5 standing on its own bench (base at [0.05, 0.5, 0.1] m
  in the Panda's world, turned -90 deg about z) around a 10 cm circle, pressing 15 N down on the
  Panda's table. The leader's tool pose is mapped into the follower's world by leader.transform.
initial_pose: [0.6, 0.0, 0.22, 0.0, 0.0, pi]   # 2 cm above the circle's start, at rest
leader:
  robot_file: ../../robots/ur5.yaml
  initial_guess: [0.2, -1.3, 2.0, -2.3, -1.571, -1.4]
  transform: {translation: [0.05, 0.5, 0.1], rpy: [0.0, 0.0, -pi/2]}
  trajectory:   # in the follower's world (the leader base maps it through leader.transform)
    type: circle
    center: [0.5, 0.0, 0.20]
    radius: 0.1
    angular_velocity: 0.9
    plane: xy
    orientation: [0.0, 0.0, pi]
