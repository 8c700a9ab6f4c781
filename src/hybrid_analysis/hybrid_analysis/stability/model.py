"""The sampled-data force-axis model (re-export of :mod:`hybrid_common.force_axis`).

The numeric model moved to ``hybrid_common`` so the follower's gain schedule (``hybrid_robust``) can use it
without importing the analysis package; every name stays importable from here.
"""

from hybrid_common.force_axis import (
    DEFAULT_PERIOD,
    MAX_DELAY_STEPS,
    SETTLING_BAND,
    THESIS_KFD,
    THESIS_KFP,
    approach_speed,
    check_delay,
    check_positive,
    expm,
    force_axis_continuous_poles,
    force_axis_discrete_matrix,
    force_axis_discrete_poles,
    force_axis_integral_matrix,
    plant_discretisation,
    settling_time,
    spectral_radius,
)

__all__ = [
    'DEFAULT_PERIOD',
    'MAX_DELAY_STEPS',
    'SETTLING_BAND',
    'THESIS_KFD',
    'THESIS_KFP',
    'approach_speed',
    'check_delay',
    'check_positive',
    'expm',
    'force_axis_continuous_poles',
    'force_axis_discrete_matrix',
    'force_axis_discrete_poles',
    'force_axis_integral_matrix',
    'plant_discretisation',
    'settling_time',
    'spectral_radius',
]
