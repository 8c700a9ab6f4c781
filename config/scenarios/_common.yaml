# Common setup of the thesis's chapter 5 simulations. Every scenario `extends` this file and
# states only what differs. Units SI, angles rad (expressions such as -pi/2 are accepted).
duration_s: 20.0
control_period_s: 0.01          # 100 Hz control, zero-order hold (thesis: RK4 at 10 ms)
robot_file: ../robot.yaml
initial_pose: [0.0, 0.6, 1.0, 0.0, 1.0, 0.0]     # X(0) of eq. 5.1, at rest
initial_guess: [3.0, -2.88, 1.43, -1.51, 0.99, -3.0]  # IK seed for X(0); see note below

leader:
  # The leader is a real simulated arm tracking X_d(t) with its own controller; it starts on its
  # desired trajectory (pose and velocity at t = 0), as the thesis's reference does.
  start: on_trajectory
  initial_guess: [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]
  trajectory: {type: constant, pose: [0.0, 0.8, 1.0, 0.0, 0.0, -pi]}   # eq. 5.2
  gains:
    K_p: [400, 400, 400, 100, 100, 100]
    K_d: [40, 40, 40, 20, 20, 20]
  transform: {translation: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}   # leader base in the follower world

follower:
  controller: hybrid_thesis
  selection_force: [0, 1, 0, 0, 0, 0]   # S_f: force control along the wall normal y; S_p = I - S_f
  gains:                                 # Table A.3
    K_pp: [400, 400, 400, 100, 100, 100]
    K_pd: [40, 40, 40, 20, 20, 20]
    K_fp: [10, 10, 10, 1, 1, 1]
    K_fd: [40, 40, 40, 10, 10, 10]
  jacobian_damping: 1.0e-6              # γ of J_a^T (J_a J_a^T + γ I)^-1

wall:
  normal: [0.0, 1.0, 0.0]   # plane y = 0.8 m, robot on the y < 0.8 side; frictionless
  position: 0.8
  model: repulsive
  repulsive:
    # The thesis (5.1) gives rho0 = 0.05 m but not eta. eta sets where the equilibrium lies and
    # so the local stiffness k_loc = -dF/drho (~1/rho^4) that the sampled 100 Hz loop (Table A.3
    # gains, no delay) must hold: stable for k_loc < ~5000 N/m (python -m hybrid_analysis.stability
    # --contact repulsive --eta ETA --force F; docs/stability.md section 3).
    # The scenarios use F_d = 8..30 N (const_ramp reaches 30 N). eta = 2e-3 N m^3 is the smallest
    # one-significant-digit eta whose spectral radius stays <= 0.98 over 10-30 N at the const_step
    # contact pose: 0.853 at 10 N (rho = 37.2 mm from the wall), 0.916 at 20 N (32.6 mm), 0.979
    # at 30 N (29.9 mm); stable up to 33.4 N (1.5e-3 gives 0.981 at 30 N). The previous
    # eta = 1.3e-4 (10 N at 19.9 mm) was stable only for F_d < 23.2 N: const_ramp went unstable
    # after t ~ 13 s. With the force one step old no eta is stable above ~12.5 N (12.0 N here).
    eta: 2.0e-3
    rho0: 0.05
    rho_min: 1.0e-3   # below this the field continues along its tangent (finite force at rho -> 0)
  spring_damper: {stiffness: 1.0e4, damping: 50.0}

sensor:
  frame_id: follower_ft_sensor   # the flange frame; wrench on the sensor, expressed in it
  noise_std: [0, 0, 0, 0, 0, 0]
  bias: [0, 0, 0, 0, 0, 0]
  cutoff_hz: 0.0                 # 0 = no low-pass filter (thesis reproduction)

plant:
  integrator: rk4
  substeps: 2   # RK4 sub-steps per 10 ms control period, torque held
