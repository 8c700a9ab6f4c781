"""Every figure of one operating point (what the command line prints): :func:`analyse_force_axis`."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hybrid_analysis.stability.boundaries import (
    approximate_max_stiffness,
    gain_margin,
    max_stable_force,
    max_stable_stiffness,
)
from hybrid_analysis.stability.impact import impact_first_sample_force, impact_peak_force
from hybrid_analysis.stability.model import (
    DEFAULT_PERIOD,
    THESIS_KFD,
    THESIS_KFP,
    approach_speed,
    check_delay,
    check_positive,
    force_axis_continuous_poles,
    force_axis_discrete_poles,
    settling_time,
)
from hybrid_analysis.stability.wall import DEFAULT_FORCE, ContactSpec


@dataclass
class ForceAxisReport:
    w: float
    w_source: str
    kfp: float
    kfd: float
    contact: str
    stiffness: float  # k (local stiffness for repulsive)
    damping: float
    operating_force: float
    operating_penetration: float  # δ* (negative: distance in front of the wall, repulsive)
    period: float
    delay_steps: int
    delay_state: bool
    continuous_poles: list[complex]
    continuous_settling_time: float
    discrete_poles: list[complex]
    spectral_radius: float
    stable: bool
    discrete_settling_time: float
    equivalent_continuous_poles: list[complex]  # ln(z)/T of the two non-delay poles
    approach_speed: float
    k_max: float | None
    gain_margin: float | None
    k_max_by_delay: dict[int, float | None]
    k_max_rule_of_thumb: float  # 2 (K_fd / (w (K_fp - 1)) + d) / T, delay 0
    max_stable_force: float | None  # repulsive only: largest stable operating force at this w
    impact_first_sample_force: float | None  # spring_damper only: worst first-period force at contact speed
    impact_peak_force_range: tuple[float, float] | None  # reduced sampled loop, over the contact phase

    def to_json(self) -> dict[str, Any]:
        def enc(v: Any) -> Any:
            if isinstance(v, complex):
                return {'re': v.real, 'im': v.imag}
            if isinstance(v, float) and not math.isfinite(v):
                return None if math.isnan(v) else ('inf' if v > 0 else '-inf')
            if isinstance(v, (list, tuple)):
                return [enc(x) for x in v]
            if isinstance(v, dict):
                return {str(k): enc(x) for k, x in v.items()}
            return v

        return {k: enc(v) for k, v in asdict(self).items()}


def analyse_force_axis(
    w: float,
    kfp: float = THESIS_KFP,
    kfd: float = THESIS_KFD,
    contact: ContactSpec | None = None,
    operating_force: float = DEFAULT_FORCE,
    period: float = DEFAULT_PERIOD,
    delay_steps: int = 0,
    delay_state: bool = False,
    w_source: str = 'given',
) -> ForceAxisReport:
    """Every figure the CLI prints, for one operating point."""
    contact = contact or ContactSpec()
    delay = check_delay(delay_steps)
    k, d, delta_star = contact.linearise(check_positive(operating_force, 'force'))
    poles = _pole_figures(w, kfp, kfd, k, d, period, delay, delay_state)
    kmax = {D: max_stable_stiffness(w, kfp, kfd, d, period, D, delay_state) for D in sorted({0, 1, delay})}
    v0 = approach_speed(w, kfp, kfd, operating_force)
    impact = _impact_figures(w, kfp, kfd, contact, operating_force, period, delay, v0, k, d)
    return ForceAxisReport(
        w=float(w),
        w_source=w_source,
        kfp=float(kfp),
        kfd=float(kfd),
        contact=contact.model,
        stiffness=float(k),
        damping=float(d),
        operating_force=float(operating_force),
        operating_penetration=float(delta_star),
        period=float(period),
        delay_steps=delay,
        delay_state=delay_state,
        **poles,
        approach_speed=v0,
        k_max=kmax[delay],
        gain_margin=gain_margin(w, kfp, kfd, k, d, period, delay, delay_state),
        k_max_by_delay=kmax,
        k_max_rule_of_thumb=approximate_max_stiffness(w, kfp, kfd, d, period),
        max_stable_force=_max_stable_force(w, kfp, kfd, contact, period, delay, delay_state),
        **impact,
    )


def _pole_figures(
    w: float, kfp: float, kfd: float, k: float, d: float, period: float, delay: int, delay_state: bool
) -> dict[str, Any]:
    """The :class:`ForceAxisReport` fields of the continuous and the sampled loop's poles."""
    cont = force_axis_continuous_poles(w, kfp, kfd, k, d)
    disc = force_axis_discrete_poles(w, kfp, kfd, k, d, period, delay, delay_state)
    rho = float(np.max(np.abs(disc)))
    # The two "plant" poles: the ones nearest exp(s T) of the continuous poles.
    nonzero = [complex(z) for z in disc if abs(z) > 1e-12]
    equivalent = [complex(np.log(z) / period) for z in nonzero[:2]] if len(nonzero) >= 2 else []
    return {
        'continuous_poles': [complex(p) for p in cont],
        'continuous_settling_time': settling_time(cont),
        'discrete_poles': [complex(z) for z in disc],
        'spectral_radius': rho,
        'stable': rho < 1.0,
        'discrete_settling_time': settling_time(disc, period),
        'equivalent_continuous_poles': equivalent,
    }


def _impact_figures(
    w: float,
    kfp: float,
    kfd: float,
    contact: ContactSpec,
    operating_force: float,
    period: float,
    delay: int,
    v0: float,
    k: float,
    d: float,
) -> dict[str, Any]:
    """The :class:`ForceAxisReport` impact fields at approach speed ``v0`` (None where not applicable)."""
    first = impact_first_sample_force(w, v0, k, d, period) if contact.model == 'spring_damper' else None
    try:
        peak: tuple[float, float] | None = impact_peak_force(w, kfp, kfd, contact, operating_force, period, delay)
    except ArithmeticError:  # the reduced loop diverged (far outside the stable region)
        peak = None
    return {'impact_first_sample_force': first, 'impact_peak_force_range': peak}


def _max_stable_force(
    w: float, kfp: float, kfd: float, contact: ContactSpec, period: float, delay: int, delay_state: bool
) -> float | None:
    """Repulsive wall: the largest stable operating force at this w; None for the spring_damper wall."""
    if contact.model != 'repulsive':
        return None
    return max_stable_force(w, kfp, kfd, contact.eta, contact.rho0, contact.rho_min, period, delay, delay_state)
