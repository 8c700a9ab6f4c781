"""Simulated world of the hybrid force/motion project: the thesis's arm, contact physics, the plant."""
