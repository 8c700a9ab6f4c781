# Not a thesis scenario: circle_step with the follower starting 2 cm in front of the wall at the
# leader's start orientation, so the run has no pi-rad initial reorientation. Used for realtime
# demos and the timing benchmarks, where the violent start of the thesis's X(0) makes the result
# depend on scheduling (an off-grid delay of one command in the first 0.3 s can send the wrist the
# other way round, through a singularity).
extends: ../_circle.yaml
name: circle_step_near
thesis_figure: '5.6 (variant)'
description: Circle on the wall with a force step; the follower starts near the leader's start pose.
initial_pose: [0.2, 0.78, 1.0, 0.0, 0.0, -pi]
initial_guess: [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]
follower:
  force_reference: {axis: y, terms: [{type: constant, value: 10}, {type: step, time: 5.0, height: 10}]}
wall:
  model: spring_damper   # the realistic default for runs that are not thesis reproductions (DESIGN 6)
  # k = 2e3 N/m: below the largest stiffness the sampled force loop holds with a one-step sensing
  # delay (3131 N/m, python -m hybrid_analysis.stability --delay-steps 1). In realtime the
  # state -> command latency (p50 ~1.4 ms, p99 ~3 ms) and commands that miss their tick act like
  # such a delay: at k = 1e4 (stable in lockstep, k_max 16266 N/m without delay) the realtime run
  # bounces (force RMS error ~27 N), at 2e3 it tracks to ~1 mN.
  spring_damper: {stiffness: 2.0e3, damping: 50.0}
