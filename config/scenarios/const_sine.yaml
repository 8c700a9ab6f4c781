extends: _common.yaml
name: const_sine
thesis_figure: '5.5'
description: Constant position reference on the wall, sinusoidal force F_d = 10 + 2 sin 2t N (eq. 5.5).
follower:
  force_reference: {axis: y, terms: [{type: constant, value: 10}, {type: sine, amplitude: 2, angular_frequency: 2}]}
