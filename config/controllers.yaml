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
    # Position loop on all axes, reference shifted by x_F = C_P F_e + C_I int(F_e) on the force axes A.
    K_P: [400, 400, 400, 100, 100, 100]
    K_D: [40, 40, 40, 20, 20, 20]
    C_P: [0.0037779, 0.0037779, 0.0037779, 0, 0, 0]   # (omega_f^2 - K_P) / (K_P k0)  [m/N]
    C_I: [0.018889, 0.018889, 0.018889, 0, 0, 0]      # C_P omega_i  [m/(N s)]
    position_offset_limit_m: 0.05         # |C_I int(F_e)| <= 50 mm
    integrate_above_N: 0.5
    force_axes: [1, 1, 1, 1, 1, 1]        # A: textbook Chiaverini-Sciavicco, no selection matrix (the PI acts
                                          # on the whole force vector where C_P, C_I > 0); selection_force: A = S_f
                                          # (the comparison's parallel_selected)
  impedance:
    # M_d X_e'' + D_d X_e' + K_d X_e = F - F_d on all six axes: Table A.3 dynamics with mass M.
    # The F_d term is the reference offset X_r = X_l + F_d / K_d (K_d (X_r - X) = K_d X_e + F_d).
    M_d: [0.66175, 0.66175, 0.66175, 0.66175, 0.66175, 0.66175]   # kg (kg m^2 on the Euler rows)
    D_d: [26.470, 26.470, 26.470, 13.235, 13.235, 13.235]         # M K_pd
    K_d: [264.70, 264.70, 264.70, 66.175, 66.175, 66.175]         # M K_pp
    force_reference: true                 # reference offset by F_d/K_d; false: classic impedance, F_d ignored
  admittance:
    # M_a D'' + D_a D' + K_a D = F_d - F on the selected axes, inner loop tracks X_c = X_l + D.
    M_a: [0.66175, 0.66175, 0.66175, 0.66175, 0.66175, 0.66175]
    D_a: [26.470, 26.470, 26.470, 13.235, 13.235, 13.235]
    K_a: [264.70, 264.70, 264.70, 66.175, 66.175, 66.175]
    selected_axes: selection_force        # admittance only where force is specified (S_f), as one would
                                          # configure admittance_controller's selected_axes for this task
    inner_loop: joint_pd                  # the robot's position servo: differential IK of X_c, joint PD + g(q)
                                          # (ideal: the thesis's position loop, ID + J^T F, = impedance)
    # joint servo, by the rule: the Table A.3 translational loop in joint space at the gain pose,
    # tau = M_c (omega^2 (q_c - q) + 2 zeta omega (q_c' - q')) + g(q), M_c = M(q at gain_pose)
    inner_omega: 20.0                     # sqrt(K_pp) [rad/s]
    inner_zeta: 1.0                       # K_pd / (2 omega)
    ik_gain: 20.0                         # lambda of the differential IK = omega [1/s]
    gain_pose: [0.0, 0.762834, 1.0, 0.0, 0.0, -pi]      # X_c, as raibert_craig's
    gain_pose_guess: [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]
    K_pp: [400, 400, 400, 100, 100, 100]  # inner_loop: ideal only (Table A.3), ID + J^T F
    K_pd: [40, 40, 40, 20, 20, 20]
    offset_limit_m: 0.1
  hybrid_robust:
    # The thesis's law (follower.gains, Table A.3) with the extensions R.1-R.6 of
    # src/hybrid_follower/hybrid_follower/robust_law.py (docs/robust_law.md); all switches false = hybrid_thesis
    # bit for bit. Fixed numbers, set ONCE by the rule written next to each (never per case):
    contact_transition: true      # R.1 bounded approach speed, contact hysteresis, F_d ramp-in, re-approach
    gain_schedule: true           # R.2 RLS stiffness + delay from ages -> (K_fp, K_fd, K_fi) table on the normal
    force_integral: true          # R.3 integral of F_e in contact only, clamped
    select_force_error: true      # R.4 alpha_f = W K_fp S_f F_e (tangential forces kept out of the normal)
    tool_compensation: true       # R.5 tool weight off the reading and onto tau; free-space bias tare
    rotation_error: true          # R.6 orientation error from R_l R^T (quaternion log), geometric omega rows
    approach_speed_m_s: 0.4       # v_free: the thesis's terminal approach speed w K_fp F_d / K_fd at 10 N (0.42)
    guard_distance_m: 0.015       # s_g: v_c from 15 mm before the expected surface (the leader's X_l,n): covers the
                                  # comparison's +-5 mm wall-position cases with 10 mm to spare
    guard_gain_per_s: 5.0         # g_b: the speed falls linearly to v_c over (v_free - v_c) / g_b ~ 80 mm (K_fd / 8)
    impact_fraction: 1.0          # beta: first-period impact <= beta |F_d| on every wall up to stiffness_max_N_m
    stiffness_max_N_m: 1.0e+6     # k_max: the stiffest wall of the issue's range
    contact_on_N: 1.0             # f_on: 10 % of the scenarios' smallest F_d (10 N)
    contact_off_N: 0.3            # f_off
    contact_loss_s: 0.05          # 5 periods below f_off = loss of contact (a stiff wall's bounce is < 1 period)
    force_rate_N_s: 40.0          # r: F_ref ramps 10 N in 0.25 s (the loop's settling time at Table A.3)
    stiffness_prior_N_m: 1.0e+4   # k-hat at first contact: the shipped spring wall (the range's geometric middle)
    forgetting: 0.98              # RLS lambda: memory T / (1 - lambda) = 0.5 s
    delay_window: 20              # D-hat = max age over the last 20 readings / T
    integral_gain_per_s: 5.0      # K_fi when not scheduled: K_fd / 8, as the comparison laws' omega_i
    integral_limit_N: 20.0        # |K_fi z| <= 20 N (as the comparison laws)
    tool: {mass: 0.0, center_of_mass: [0.0, 0.0, 0.0]}   # kg, m in the sensor frame (set it per scenario)
    tare_time_s: 0.3              # bias = mean compensated free-space reading over 0.3 s (normal held still)
    tare_max_force_N: 5.0         # a compensated reading above 5 N (half the scenarios' smallest F_d) is contact or a
                                  # wrong tool, not bias + noise: never averaged in, it ends the tare (counted)
    schedule_mobility: 0.176329    # w0 of the schedule: w at the tuning point X_c above; box w0 / 1.25 .. w0 * 1.25
    schedule_damping: 50.0        # d of the spring_damper walls; the box includes d = 0 (the repulsive field)
