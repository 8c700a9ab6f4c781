extends: _circle.yaml
name: circle_sine
thesis_figure: '5.8'
description: Circle on the wall, sinusoidal force F_d = 10 + 2 sin 2t N.
follower:
  force_reference: {axis: y, terms: [{type: constant, value: 10}, {type: sine, amplitude: 2, angular_frequency: 2}]}
