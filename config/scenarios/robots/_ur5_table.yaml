# A UR5 follower presses 15 N down on a table while it follows a leader UR5's tool (the leader moves
# freely above its own empty bench; its tool pose is the follower's reference on the table).
# Units SI, angles rad. The gains follow one rule (python -m hybrid_analysis.gain_rule SCENARIO):
# Table A.3's closed loop on every axis; K_fp on the normal z from the UR5's own inverse effective
# mass W_zz at the tuning point, so that W_zz K_fp k0 is the thesis's contact bandwidth (2797 s^-2).
duration_s: 12.0
control_period_s: 0.01
robot_file: ../../robots/ur5.yaml
initial_guess: [0.2, -1.3, 2.0, -2.3, -1.571, -1.4]   # IK seed, elbow up, wrist down

leader:
  start: on_trajectory
  initial_guess: [0.2, -1.3, 2.0, -2.3, -1.571, -1.4]
  gains:
    K_p: [400, 400, 400, 100, 100, 100]
    K_d: [40, 40, 40, 20, 20, 20]
  transform: {translation: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}

follower:
  controller: hybrid_thesis
  selection_force: [0, 0, 1, 0, 0, 0]   # force control along the table normal z; S_p = I - S_f
  gains:
    K_pp: [400, 400, 400, 100, 100, 100]
    K_pd: [40, 40, 40, 20, 20, 20]
    K_fp: [1.566, 1.566, 1.566, 1, 1, 1]   # translational: the gain rule (W_zz = 0.1786 1/kg, k0 = 1e4 N/m)
    K_fd: [40, 40, 40, 10, 10, 10]
  jacobian_damping: 1.0e-6
  force_reference: {axis: z, terms: [{type: constant, value: -15.0}]}   # F on the table: 15 N down

wall:
  note: table top z = 0.10 m (normal from the robot into the table is -z), a stiff padded surface
  normal: [0.0, 0.0, -1.0]
  position: -0.10
  model: spring_damper
  spring_damper: {stiffness: 1.0e4, damping: 50.0}

sensor:
  frame_id: follower_ft_sensor
  noise_std: [0, 0, 0, 0, 0, 0]
  bias: [0, 0, 0, 0, 0, 0]
  cutoff_hz: 0.0

plant:
  engine: builtin
  integrator: rk4
  substeps: 2
