# Franka Emika Panda from the example-robot-data wheel: 7 arm joints (redundant), fingers locked.
robot:
  description: >-
    Panda, URDF panda_description/urdf/panda.urdf. World frame = panda_link0 (z up). Tool point at
    panda_hand_tcp (between the fingertips), wrist F/T sensor at the flange panda_link8 (0.1034 m
    behind it, so the sensor reads the contact torque of that lever). The two finger joints are
    locked closed; the 7th arm joint is redundancy, held by the controllers' null-space posture term
    (no rest_posture here: each controller holds the configuration its arm started in).
  urdf: panda
  base_frame: panda_link0
  tool_frame: panda_hand_tcp
  sensor_frame: panda_link8
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  gravity: [0.0, 0.0, -9.81]
