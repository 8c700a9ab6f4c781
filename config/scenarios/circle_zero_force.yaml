extends: _circle.yaml
name: circle_zero_force
thesis_figure: '5.9, 5.10'
description: Circle with F_d = 0 - the force-controlled axis y is left uncontrolled and never reaches the wall.
follower:
  force_reference: {axis: y, terms: []}
