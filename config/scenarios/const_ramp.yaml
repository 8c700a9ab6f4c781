extends: _common.yaml
name: const_ramp
thesis_figure: '5.4'
description: Constant position reference on the wall, force ramp F_d = 10 + t N (eq. 5.4).
follower:
  force_reference: {axis: y, terms: [{type: constant, value: 10}, {type: ramp, slope: 1.0}]}
