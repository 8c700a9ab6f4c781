# Gains of the control laws the thesis's hybrid controller is compared with
# (src/hybrid_follower/hybrid_follower/controllers.py; select one with follower.controller).
# hybrid_thesis and position take their gains from follower.gains (Table A.3) instead.
#
# Tuned ONCE, by one rule, on the default setup - never per scenario or per perturbation
# (controllers.tuning_rule() recomputes every number below; test/test_controllers.py checks them):
#  1. Position axes: the Table A.3 closed loop in every law: K_pp = 400 / 100 (omega_n = 20 rad/s
#     translational, 10 rad/s rotational), K_pd = 40 / 20 (zeta = 1).
#  2. Force axis (the wall normal y): the thesis's own force loop  y'' = w K_fp F_e - K_fd y'  is
#     matched at the tuning point - the default scenario's contact equilibrium at F_d(0) = 10 N:
#     X_c = [0, 0.762834, 1, 0, 0, -pi] (the circle centre, 37.17 mm off the repulsive wall, arm at
#     rest), where w = e_y^T J_a M^-1 J^T e_y = 0.176329 1/kg and the wall's local stiffness is
#     k0 = 1586.4 N/m. Matched = the same damping K_fd = 40 1/s and the same contact bandwidth
#     omega_f^2 = w K_fp k0 = 2797.2 s^-2 (52.9 rad/s), INCLUDING any spring a law keeps on the
#     normal: parallel K_P (1 + C_P k0) = omega_f^2; impedance/admittance (K + k0) / M = omega_f^2
#     with K / M = K_pp (one target impedance on all translational axes) -> M = 0.66175 kg.
#     Raibert-Craig and Yoshikawa have no normal spring: 1 + K_fP = K_fp matches at any stiffness.
#  3. Integral action, where a law has one: corner omega_i = K_fd / 8 = 5 rad/s (an eighth of the
#     Routh limit of the matched loop on a rigid wall), bounded (anti-windup) and only integrating
#     while |F| on the axis exceeds integrate_above_N (no wind-up on the free-space approach).
# Force-loop gains are given for the three translational axes (only the S_f axes use them);
# rotational entries are 0 because no scenario force-controls a moment.
tuning:
  scenario: circle_step                       # run_all.py's default scenario
  contact_pose_guess: [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]   # IK seed for X_c
  integral_fraction: 0.125                    # omega_i = integral_fraction * K_fd
  # results of the rule, for reference: X_c = [0, 0.762834, 1, 0, 0, -pi], w = 0.176329 1/kg,
  # k0 = 1586.36 N/m, omega_f^2 = 2797.22 s^-2, M = 0.661750 kg

controllers:
  raibert_craig:
    # Joint-space PD on J_a^-1-mapped task errors, gain matrix M(q_c) x task gains (constant), + g(q);
    # force through J^T: F_d + K_fP F_e + K_fI int(F_e) - D_f X'.
    K_pp: [400, 400, 400, 100, 100, 100]
    K_pd: [40, 40, 40, 20, 20, 20]
    gain_pose: [0.0, 0.762834, 1.0, 0.0, 0.0, -pi]      # X_c (M_c = M(q_c))
    gain_pose_guess: [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]
    K_fP: [9, 9, 9, 0, 0, 0]              # K_fp - 1: 1 + K_fP = 10 = the thesis's force gain
    K_fI: [50, 50, 50, 0, 0, 0]           # (1 + K_fP) omega_i  [1/s]
    D_f: [226.85, 226.85, 226.85, 0, 0, 0]   # K_fd / w  [N s/m]
    force_integral_limit_N: 20.0          # |K_fI int(F_e)| <= 20 N per axis
    integrate_above_N: 0.5
  yoshikawa:
    # Constant constraint frame E = I; position feedback on E_P, normal damping K_fd on E_F,
    # force F_d + K_fP F_e + K_fI int(F_e) through J^T.
    K_pp: [400, 400, 400, 100, 100, 100]
    K_pd: [40, 40, 40, 20, 20, 20]
    K_fd: [40, 40, 40, 10, 10, 10]        # Table A.3 K_fd, acceleration damping of the force axes [1/s]
    K_fP: [9, 9, 9, 0, 0, 0]
    K_fI: [50, 50, 50, 0, 0, 0]
    force_integral_limit_N: 20.0
    integrate_above_N: 0.5
  parallel:
    # Position loop on all axes, reference shifted by x_F = C_P F_e + C_I int(F_e) on the S_f axes.
    K_P: [400, 400, 400, 100, 100, 100]
    K_D: [40, 40, 40, 20, 20, 20]
    C_P: [0.0037779, 0.0037779, 0.0037779, 0, 0, 0]   # (omega_f^2 - K_P) / (K_P k0)  [m/N]
    C_I: [0.018889, 0.018889, 0.018889, 0, 0, 0]      # C_P omega_i  [m/(N s)]
    position_offset_limit_m: 0.05         # |C_I int(F_e)| <= 50 mm
    integrate_above_N: 0.5
  impedance:
    # M_d X_e'' + D_d X_e' + K_d X_e = F - F_d on all six axes: Table A.3 dynamics with mass M.
    M_d: [0.66175, 0.66175, 0.66175, 0.66175, 0.66175, 0.66175]   # kg (kg m^2 on the Euler rows)
    D_d: [26.470, 26.470, 26.470, 13.235, 13.235, 13.235]         # M K_pd
    K_d: [264.70, 264.70, 264.70, 66.175, 66.175, 66.175]         # M K_pp
    force_reference: true                 # false: classic impedance, F_d ignored
  admittance:
    # M_a D'' + D_a D' + K_a D = F_d - F on the selected axes, inner loop tracks X_l + D.
    M_a: [0.66175, 0.66175, 0.66175, 0.66175, 0.66175, 0.66175]
    D_a: [26.470, 26.470, 26.470, 13.235, 13.235, 13.235]
    K_a: [264.70, 264.70, 264.70, 66.175, 66.175, 66.175]
    selected_axes: selection_force        # admittance only where force is specified (S_f), as one would
                                          # configure admittance_controller's selected_axes for this task
    K_pp: [400, 400, 400, 100, 100, 100]  # inner position loop (Table A.3), ID + J^T F
    K_pd: [40, 40, 40, 20, 20, 20]
    offset_limit_m: 0.1
