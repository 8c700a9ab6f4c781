"""Metrics, bag analysis, plots, report, stability tool and the comparison engine."""
