extends: _position.yaml
name: position_wall_farther
thesis_figure: '5.13'
description: Pure position control; the reference lies 0.5 % beyond the wall (y = 0.8 x 1.005 = 0.804 m) and the arm presses excessively.
leader:
  trajectory: {center: [0.0, 0.804, 1.0]}
