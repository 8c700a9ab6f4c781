"""The wall along the normal for the stability analysis: spring_damper (k, d) or the repulsive field.

The repulsive field of the thesis is linearised at the distance ρ* where it gives the operating
force: k_loc = -dF/dρ(ρ*) = η (3/ρ*⁴ - 2/(ρ0 ρ*³)), d = 0 (a *local* result, docs/stability.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from arm_sim.contact import repulsive_distance_for_force, repulsive_force, repulsive_stiffness

from hybrid_analysis.stability.model import check_positive

DEFAULT_STIFFNESS = 1e4
"""spring_damper k [N/m]: ``wall.spring_damper.stiffness`` of config/scenarios/_common.yaml."""

DEFAULT_DAMPING = 50.0
"""spring_damper d [N s/m]: ``wall.spring_damper.damping`` of config/scenarios/_common.yaml."""

DEFAULT_ETA = 2e-3
"""Repulsive η [N m³]: ``wall.repulsive.eta`` of config/scenarios/_common.yaml (checked by test_stability.py)."""

DEFAULT_RHO0 = 0.05
"""Repulsive distance of influence ρ0 [m] (thesis 5.1; config/scenarios/_common.yaml)."""

DEFAULT_RHO_MIN = 1e-3
"""Repulsive tangent-continuation distance [m] (config/scenarios/_common.yaml)."""

DEFAULT_FORCE = 10.0
"""Operating force F_d [N]: the first F_d of const_step and circle_step (eq. 5.3)."""


def repulsive_linearisation(
    force: float, eta: float, rho0: float = DEFAULT_RHO0, rho_min: float = DEFAULT_RHO_MIN
) -> tuple[float, float]:
    """(ρ*, k_loc): the distance where the repulsive field gives ``force`` and its local stiffness -dF/dρ."""
    force = check_positive(force, 'force')
    eta = check_positive(eta, 'eta')
    rho0 = check_positive(rho0, 'rho0')
    rho_min = check_positive(rho_min, 'rho_min')
    if rho_min >= rho0:
        raise ValueError(f'rho_min: expected < rho0 = {rho0}, got {rho_min}')
    rho = repulsive_distance_for_force(force, eta, rho0)
    if rho < rho_min:  # the tangent continuation: F linear in ρ below rho_min
        slope = repulsive_stiffness(rho_min, eta, rho0, rho_min)
        f_min = repulsive_force(rho_min, eta, rho0, rho_min)
        return rho_min - (force - f_min) / slope, slope
    return rho, repulsive_stiffness(rho, eta, rho0, rho_min)


@dataclass(frozen=True)
class ContactSpec:
    """The wall along the normal: ``spring_damper`` (k, d) or ``repulsive`` (η, ρ0, ρ_min)."""

    model: str = 'spring_damper'
    stiffness: float = DEFAULT_STIFFNESS
    damping: float = DEFAULT_DAMPING
    eta: float = DEFAULT_ETA
    rho0: float = DEFAULT_RHO0
    rho_min: float = DEFAULT_RHO_MIN

    def __post_init__(self) -> None:
        if self.model not in ('spring_damper', 'repulsive'):
            raise ValueError(f"contact: expected 'spring_damper' or 'repulsive', got {self.model!r}")
        check_positive(self.stiffness, 'stiffness')
        check_positive(self.damping, 'damping', allow_zero=True)
        check_positive(self.eta, 'eta')
        check_positive(self.rho0, 'rho0')
        if not 0 < self.rho_min < self.rho0:
            raise ValueError(f'rho_min: expected 0 < rho_min < rho0 = {self.rho0}, got {self.rho_min}')

    def force(self, delta: float, delta_dot: float) -> float:
        """F on penetration δ (> 0 inside the wall), as arm_sim.contact.Wall.normal_force."""
        if self.model == 'repulsive':
            return repulsive_force(-delta, self.eta, self.rho0, self.rho_min)
        if delta <= 0.0:
            return 0.0
        return max(0.0, self.stiffness * delta + self.damping * delta_dot)

    def linearise(self, force: float) -> tuple[float, float, float]:
        """(k, d, δ*) of the linearised wall at the operating force."""
        if self.model == 'repulsive':
            rho, k = repulsive_linearisation(force, self.eta, self.rho0, self.rho_min)
            return k, 0.0, -rho
        return self.stiffness, self.damping, force / self.stiffness
