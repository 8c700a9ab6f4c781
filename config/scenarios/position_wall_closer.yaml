extends: _position.yaml
name: position_wall_closer
thesis_figure: '5.12'
description: Pure position control; the controller believes the wall is 0.5 % closer than it is - the circle runs at y = 0.8 x 0.995 = 0.796 m and never reaches the wall at 0.8 m.
leader:
  trajectory: {center: [0.0, 0.796, 1.0]}
