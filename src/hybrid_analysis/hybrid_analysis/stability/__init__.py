"""Stability of the hybrid controller's force axis: continuous, sampled-data (ZOH) and delayed.

The thesis proves the position loop (4.42-4.44) and leaves the force loop open (4.45). Along the
wall normal y, with the exact model, the measured force F fed forward through J^T F (4.29) and
S_f selecting y only, the task-space dynamics are (4.16, 4.45)

    ÿ = u_y + w (F_used - F(t)),    u_y = w K_fp (F_d - F_used) - K_fd ẏ,    w = e_y^T W e_y,

where W = J_a M^-1 J^T (4.17) and only W's column y matters because F acts along y only.
In continuous time (F_used = F(t)) and on a Kelvin-Voigt wall F = k δ + d δ̇ (δ = penetration)
this is the linear second-order loop

    s² + (K_fd + w K_fp d) s + w K_fp k = 0.                                 (continuous poles)

The controller, however, samples every T seconds and holds its torque (zero-order hold): the
commanded acceleration u_k *and* the feed-forward w F_k are held while the contact force F(t)
keeps acting continuously. Between samples the plant is therefore the LTI system

    ẋ = A x + B v_k,   x = [δ, ẏ],   A = [[0, 1], [-w k, -w d]],   B = [0, 1]^T,
    v_k = w K_fp F_d + w (1 - K_fp) F_used,k - K_fd ẏ_k,   F_used,k = k δ_{k-D} + d ẏ_{k-D},

which is discretised exactly (Φ = e^{AT}, Γ = ∫_0^T e^{As} ds B, matrix exponential by Padé
scaling-and-squaring, numpy only). D = ``delay_steps`` models a force measurement that is D
control periods old (the state ẏ is current unless ``delay_state=True``). The closed-loop
discrete matrix acts on z_k = [x_k, x_{k-1}, ..., x_{k-D}] (2 (D + 1) states); the loop is
stable iff its spectral radius is < 1.

The repulsive field of the thesis is linearised at the distance ρ* where it gives the operating
force: k_loc = -dF/dρ(ρ*) = η (3/ρ*⁴ - 2/(ρ0 ρ*³)), d = 0. That is a *local* result: the field
stiffens like 1/ρ⁴ toward the wall, so a transient that dips closer sees a larger stiffness
(see docs/stability.md). :func:`simulate_force_axis` integrates the nonlinear, unilateral,
sampled 1-D loop for such questions (impact peak, bouncing).

CLI: ``python -m hybrid_analysis.stability --help`` (console script ``stability``).
Pure numpy; the model is only needed for :func:`mobility_along_normal` and ``--scenario``.

Modules (this package re-exports their public names, so ``from hybrid_analysis import stability``
gives the whole tool):

* :mod:`~hybrid_analysis.stability.model`: the sampled-data force-axis model (continuous poles, exact
  ZOH discretisation, closed-loop matrix, spectral radius, settling time, approach speed);
* :mod:`~hybrid_analysis.stability.wall`: the wall (:class:`ContactSpec`, repulsive linearisation);
* :mod:`~hybrid_analysis.stability.boundaries`: k_max, the largest stable operating force, the gain margin;
* :mod:`~hybrid_analysis.stability.impact`: the nonlinear reduced loop and the impact-force bounds;
* :mod:`~hybrid_analysis.stability.varying`: Lyapunov bounds on a slowly varying mobility w(t);
* :mod:`~hybrid_analysis.stability.mobility`: w = n^T W n from the robot model at a scenario's contact pose;
* :mod:`~hybrid_analysis.stability.operating_point`: every figure of one operating point;
* :mod:`~hybrid_analysis.stability.region`: the stable-region figure;
* :mod:`~hybrid_analysis.stability.cli`: the command line.
"""

from hybrid_analysis.stability.boundaries import (
    approximate_max_stiffness,
    gain_margin,
    max_stable_force,
    max_stable_stiffness,
)
from hybrid_analysis.stability.cli import build_parser, format_report, main
from hybrid_analysis.stability.impact import impact_first_sample_force, impact_peak_force, simulate_force_axis
from hybrid_analysis.stability.mobility import (
    contact_configuration,
    mobility_along_normal,
    mobility_along_trajectory,
    scenario_mobility,
)
from hybrid_analysis.stability.model import (
    DEFAULT_PERIOD,
    SETTLING_BAND,
    THESIS_KFD,
    THESIS_KFP,
    approach_speed,
    expm,
    force_axis_continuous_poles,
    force_axis_discrete_matrix,
    force_axis_discrete_poles,
    force_axis_integral_matrix,
    plant_discretisation,
    settling_time,
    spectral_radius,
)
from hybrid_analysis.stability.operating_point import ForceAxisReport, analyse_force_axis
from hybrid_analysis.stability.region import plot_stability_region, stability_region_grid
from hybrid_analysis.stability.varying import (
    lyapunov_continuous,
    lyapunov_discrete,
    relative_rate_bound,
    sampled_rate_bound,
)
from hybrid_analysis.stability.wall import (
    DEFAULT_DAMPING,
    DEFAULT_ETA,
    DEFAULT_FORCE,
    DEFAULT_RHO0,
    DEFAULT_RHO_MIN,
    DEFAULT_STIFFNESS,
    ContactSpec,
    repulsive_linearisation,
)

__all__ = [
    'DEFAULT_DAMPING',
    'DEFAULT_ETA',
    'DEFAULT_FORCE',
    'DEFAULT_PERIOD',
    'DEFAULT_RHO0',
    'DEFAULT_RHO_MIN',
    'DEFAULT_STIFFNESS',
    'SETTLING_BAND',
    'THESIS_KFD',
    'THESIS_KFP',
    'ContactSpec',
    'ForceAxisReport',
    'analyse_force_axis',
    'approach_speed',
    'approximate_max_stiffness',
    'build_parser',
    'contact_configuration',
    'expm',
    'force_axis_continuous_poles',
    'force_axis_discrete_matrix',
    'force_axis_discrete_poles',
    'force_axis_integral_matrix',
    'format_report',
    'gain_margin',
    'impact_first_sample_force',
    'impact_peak_force',
    'lyapunov_continuous',
    'lyapunov_discrete',
    'main',
    'max_stable_force',
    'max_stable_stiffness',
    'mobility_along_normal',
    'mobility_along_trajectory',
    'plant_discretisation',
    'plot_stability_region',
    'relative_rate_bound',
    'repulsive_linearisation',
    'sampled_rate_bound',
    'scenario_mobility',
    'settling_time',
    'simulate_force_axis',
    'spectral_radius',
    'stability_region_grid',
]
