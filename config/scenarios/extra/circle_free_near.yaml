# Not a thesis scenario: circle_zero_force (F_d = 0: the force axis y is left uncontrolled and the
# follower never touches the wall) started as circle_step_near, near the leader's start pose. For the
# realtime tests that are about the graph (live topics, a follower on another host), not about the
# thesis's start: from X(0) of eq. 5.1 the wrist turns pi rad in the first 0.3 s at up to 17 rad/s,
# through a singularity, and with commands a few periods late (a busy machine) that start diverged in
# free space (test_live_topics and test_netns in a suite run of 2026-12-17; circle_step_near's header).
extends: circle_step_near.yaml
name: circle_free_near
thesis_figure: '5.9 (variant)'
description: circle_zero_force started near the leader's start pose (no pi-rad reorientation), for realtime graph tests.
follower:
  force_reference: {axis: y, terms: []}
