"""The controller comparison engine: every follower law on the same cases, cached runs, report and figures.

``scripts/compare.py`` is its command line (:func:`main`). Modules:

* :mod:`~hybrid_analysis.comparison.cases`: the laws compared and the cases (scenario + perturbation);
* :mod:`~hybrid_analysis.comparison.metrics`: the figures of merit of one run;
* :mod:`~hybrid_analysis.comparison.runner`: one run, the cache key and the cached matrix;
* :mod:`~hybrid_analysis.comparison.margins`: the linear sampled-data check of every law's normal axis,
  on the stability tool's plant model (:mod:`hybrid_analysis.stability.model`);
* :mod:`~hybrid_analysis.comparison.report` and :mod:`~hybrid_analysis.comparison.plots`: ``comparison.md``
  and its figures;
* :mod:`~hybrid_analysis.comparison.cli`: the command line.
"""

from hybrid_analysis.comparison.cases import CASES, CONTROLLER_ORDER, QUICK_CASES, Case, case_scenario
from hybrid_analysis.comparison.cli import main
from hybrid_analysis.comparison.margins import margin_table, normal_axis_spectral_radius
from hybrid_analysis.comparison.metrics import comparison_metrics
from hybrid_analysis.comparison.report import write_report
from hybrid_analysis.comparison.runner import run_matrix, simulate

__all__ = [
    'CASES',
    'CONTROLLER_ORDER',
    'QUICK_CASES',
    'Case',
    'case_scenario',
    'comparison_metrics',
    'main',
    'margin_table',
    'normal_axis_spectral_radius',
    'run_matrix',
    'simulate',
    'write_report',
]
