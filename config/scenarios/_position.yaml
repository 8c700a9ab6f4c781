# Pure position control (thesis 5.5): S_p = I, S_f = 0, force measurement ignored (no J^T F).
# Wall model: spring_damper, not the repulsive field. The repulsive field reaches rho0 = 50 mm
# in front of the wall, so a reference 0.5 % (4 mm) short of the wall would still sit deep in
# the field and press with tens of newtons - the thesis's "never achieved contact" (Fig. 5.12)
# is only reproducible with a contact that starts at the surface.
extends: _circle.yaml
follower:
  controller: position
  selection_force: [0, 0, 0, 0, 0, 0]
wall:
  model: spring_damper
  spring_damper: {stiffness: 1.0e4, damping: 50.0}
