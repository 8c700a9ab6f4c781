# The thesis's varying position reference (5.6-5.8): a circle of radius 0.2 m centred at
# [0, 0.8, 1] in the x-z plane (on the wall), traced at 0.9 rad/s, orientation [0, 0, -pi].
extends: _common.yaml
leader:
  initial_guess: [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]
  trajectory:
    type: circle
    center: [0.0, 0.8, 1.0]
    radius: 0.2
    angular_velocity: 0.9
    plane: xz
    orientation: [0.0, 0.0, -pi]
