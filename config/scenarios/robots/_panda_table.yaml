# A Panda follower (7 joints, redundant) presses 15 N down on a table while it follows a leader
# Panda's tool. The 6-D task is the hybrid law's; the 7th degree of freedom is held near Franka's
# ready pose by the dynamically consistent null-space posture term (follower.nullspace).
# Gains: the rule of python -m hybrid_analysis.gain_rule (see _ur5_table.yaml).
extends: _ur5_table.yaml
robot_file: ../../robots/panda.yaml
initial_guess: [0.0, 0.05, 0.0, -2.37, 0.0, 2.42, 0.785]     # IK seed near the ready pose, tcp down
leader:
  initial_guess: [0.0, 0.05, 0.0, -2.37, 0.0, 2.42, 0.785]
follower:
  gains:
    K_fp: [1.35, 1.35, 1.35, 1, 1, 1]   # translational: the gain rule (W_zz = 0.2073 1/kg, k0 = 1e4 N/m)
  nullspace:   # posture PD [1/s^2, 1/s], mass-scaled, projected (arm_sim.task_space.nullspace_torque)
    stiffness: 25.0
    damping: 10.0   # no rest_posture: hold the configuration the arm started in
wall:
  note: table top z = 0.20 m (normal from the robot into the table is -z), a stiff padded surface
  position: -0.20
