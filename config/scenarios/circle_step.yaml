extends: _circle.yaml
name: circle_step
thesis_figure: '5.6'
description: Circle on the wall, force step F_d = 10 + 10 u(t - 5) N.
follower:
  force_reference: {axis: y, terms: [{type: constant, value: 10}, {type: step, time: 5.0, height: 10}]}
