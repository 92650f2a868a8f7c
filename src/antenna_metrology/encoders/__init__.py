"""Elevation-mechanism errors from four encoders (Xu et al. 2023, ``shared/seeds/003_*``)."""

from __future__ import annotations

from .analysis import ERRORS, Analysis, analyze_log, channel_degrees, compare_runs, unwrap_counts
from .correction import CorrectionModel, fit_correction
from .twin import MechanismTwin, motion_profile, simulate_log

__all__ = [
    "ERRORS",
    "Analysis",
    "CorrectionModel",
    "MechanismTwin",
    "analyze_log",
    "channel_degrees",
    "compare_runs",
    "fit_correction",
    "motion_profile",
    "simulate_log",
    "unwrap_counts",
]
