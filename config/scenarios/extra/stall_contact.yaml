# Not a thesis scenario: circle_step_near with a force gain that keeps the force loop stable when the
# state -> command path lags by several periods, for the realtime stall tests (test/test_stalls.py).
# On a loaded 2-core machine realtime commands routinely come one or two periods late; with the thesis's
# K_fp = 10 the force loop on this wall is then unstable (spectral radius 1.07 with two periods of delay,
# python -m hybrid_analysis.stability --stiffness 2000 --delay-steps 2), so a run could diverge before
# any stall. K_fp = 2 on the force axis: 0.83 with two periods, 0.88 with four (--kfp 2). The stall
# tests are about what the nodes do around a stop, not about the law's delay margin (issue 14).
extends: circle_step_near.yaml
name: stall_contact
thesis_figure: '5.6 (variant)'
description: circle_step_near with K_fp = 2 on the force axis (delay-tolerant) and F_d = 10 N, for the realtime stall tests.
follower:
  gains:
    K_pp: [400, 400, 400, 100, 100, 100]
    K_pd: [40, 40, 40, 20, 20, 20]
    K_fp: [2, 2, 2, 1, 1, 1]
    K_fd: [40, 40, 40, 10, 10, 10]
  force_reference: {axis: y, terms: [{type: constant, value: 10}]}   # no step: a stall test checks recovery to it
