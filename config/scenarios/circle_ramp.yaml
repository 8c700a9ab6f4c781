extends: _circle.yaml
name: circle_ramp
thesis_figure: '5.7'
description: Circle on the wall, force ramp F_d = 10 + t N.
follower:
  force_reference: {axis: y, terms: [{type: constant, value: 10}, {type: ramp, slope: 1.0}]}
