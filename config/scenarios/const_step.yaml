extends: _common.yaml
name: const_step
thesis_figure: '5.3'
description: Constant position reference on the wall, force step F_d = 10 + 10 u(t - 5) N (eq. 5.3).
follower:
  force_reference: {axis: y, terms: [{type: constant, value: 10}, {type: step, time: 5.0, height: 10}]}
