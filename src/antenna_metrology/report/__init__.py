"""Plots and reports (needs the ``report`` extra: matplotlib). Never imported by the core."""
