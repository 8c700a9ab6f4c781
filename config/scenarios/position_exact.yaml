extends: _position.yaml
name: position_exact
thesis_figure: '5.11'
description: Pure position control, circle exactly on the wall (y = 0.8 m).
