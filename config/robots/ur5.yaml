# Universal Robots UR5 from the example-robot-data wheel (pinocchio's robot collection).
robot:
  description: >-
    UR5 (6 revolute joints), URDF ur_description/urdf/ur5_robot.urdf. World frame = base_link (z up).
    Tool point and wrist F/T sensor at tool0 (the flange), as a UR's built-in F/T sensor reads.
  urdf: ur5
  base_frame: base_link
  tool_frame: tool0
  sensor_frame: tool0
  gravity: [0.0, 0.0, -9.81]
