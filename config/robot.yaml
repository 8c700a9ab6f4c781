# The thesis's 6-DOF arm (Appendix A, Tables A.1 and A.2), similar to a KUKA KR16.
robot:
  description: >-
    Standard DH, A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i). Row 0 is a fixed base transform;
    rows 1-6 are the joints (theta = offset + q_i). SI units.
  # COM convention (the thesis gives only the distance lc_i): the COM of link i lies on the line
  # from joint i's origin O_{i-1} toward O_i at distance lc_i (continued past O_i if lc_i is
  # longer); where O_{i-1} = O_i (link 5) the direction toward O_{i+1} (at q_{i+1} = 0) is used.
  com_convention: toward_next_origin
  dh:
    - {theta: pi/2, d: 0.0, a: 0.0, alpha: pi}      # 0: fixed base
    - {theta: 0.0, d: -0.2, a: 0.2, alpha: pi/2}    # 1: q1
    - {theta: 0.0, d: 0.0, a: 1.0, alpha: 0.0}      # 2: q2
    - {theta: pi/2, d: 0.0, a: 0.1, alpha: -pi/2}   # 3: pi/2 + q3
    - {theta: 0.0, d: -0.5, a: 0.0, alpha: pi/2}    # 4: q4
    - {theta: 0.0, d: 0.0, a: 0.0, alpha: -pi/2}    # 5: q5
    - {theta: pi, d: -0.1, a: 0.0, alpha: pi}       # 6: pi + q6 (flange / wrist sensor frame)
  links:  # inertia: principal moments about the COM [kg m^2]; lc: joint origin to COM [m]
    - {mass: 10.0, inertia: [1.0, 1.0, 1.0], lc: 0.1}
    - {mass: 10.0, inertia: [1.0, 1.0, 1.0], lc: 0.5}
    - {mass: 10.0, inertia: [1.0, 1.0, 1.0], lc: 0.3}
    - {mass: 1.0, inertia: [0.1, 0.1, 0.1], lc: 0.1}
    - {mass: 1.0, inertia: [0.1, 0.1, 0.1], lc: 0.025}
    - {mass: 1.0, inertia: [0.1, 0.1, 0.1], lc: 0.075}
  gravity: [0.0, 0.0, -9.81]  # world -z; no joint friction (assumed compensated, thesis 2.1.1)
  torque_limits: null  # the thesis assumes unlimited torque; a list of 6 [N m] enables saturation
