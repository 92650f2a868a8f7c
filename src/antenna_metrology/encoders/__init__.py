"""Elevation-mechanism errors from four encoders (Xu et al. 2023, ``shared/seeds/003_*``).

A notebook session::

    import antenna_metrology as am
    from antenna_metrology import encoders

    enc = encoders.EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)
    columns, truth = encoders.simulate_log(enc, encoders.MechanismTwin(drive="dual"))
    an = encoders.analyze_log(columns, enc)
    an.statistics()["backlash"].cycle.mean_deg      # D - A, whole cycles (deg)
    model = encoders.fit_correction(an, "bearing")  # table, harmonics, TPOINT terms

The steps of :func:`analyze_log` are public on their own (:func:`check_time`,
:func:`screen_counts`, :func:`check_channels`, :func:`compensate_channel_delays`,
:func:`segment_motion`, :func:`reference_window`, :func:`separate_errors`,
:func:`error_events`, :func:`error_statistics`); the plots are in
:mod:`antenna_metrology.report.encoders`.
"""

from .analysis import (
    ERRORS,
    Analysis,
    ChannelCheck,
    ChannelScreen,
    ErrorEvents,
    ErrorStatistics,
    ErrorSummary,
    Hysteresis,
    Issue,
    RunComparison,
    Segment,
    Segmentation,
    Separation,
    StreamSummary,
    TimeCheck,
    analyze_log,
    channel_degrees,
    check_channels,
    check_delays,
    check_plausible,
    check_time,
    chunk_columns,
    compare_runs,
    compensate_channel_delays,
    convert_channels,
    error_events,
    error_statistics,
    find_error_events,
    find_glitches,
    find_stuck,
    hysteresis_loops,
    min_samples,
    reference_window,
    screen_channel,
    screen_counts,
    segment_motion,
    separate_errors,
    unwrap_counts,
)
from .correction import (
    CorrectionAccumulator,
    CorrectionModel,
    fit_correction,
    fit_correction_arrays,
    tpoint_terms,
)
from .mechanism import (
    bearing_deviation_angle_deg,
    center_distance_mm,
    dynamic_delay_error_deg,
    eccentricity_error_exact_deg,
    eccentricity_error_small_deg,
    jmin_from_y2_mm,
    minimum_backlash_mm,
)
from .model import CHANNELS, EncoderChannel, EncoderSet, GearTrain
from .selferrors import (
    DelayFit,
    EccentricityFit,
    compensate_delay,
    estimate_delay,
    fit_eccentricity,
    remove_eccentricity,
)
from .stream import EncoderStream, StreamBatch, analyze_stream, context_samples
from .twin import MechanismTwin, TwinTruth, motion_profile, simulate_log

__all__ = [
    "CHANNELS",
    "ERRORS",
    "Analysis",
    "ChannelCheck",
    "ChannelScreen",
    "CorrectionAccumulator",
    "CorrectionModel",
    "DelayFit",
    "EccentricityFit",
    "EncoderChannel",
    "EncoderSet",
    "EncoderStream",
    "ErrorEvents",
    "ErrorStatistics",
    "ErrorSummary",
    "GearTrain",
    "Hysteresis",
    "Issue",
    "MechanismTwin",
    "RunComparison",
    "Segment",
    "Segmentation",
    "Separation",
    "StreamBatch",
    "StreamSummary",
    "TimeCheck",
    "TwinTruth",
    "analyze_log",
    "analyze_stream",
    "bearing_deviation_angle_deg",
    "center_distance_mm",
    "channel_degrees",
    "check_channels",
    "check_delays",
    "check_plausible",
    "check_time",
    "chunk_columns",
    "compare_runs",
    "compensate_channel_delays",
    "compensate_delay",
    "context_samples",
    "convert_channels",
    "dynamic_delay_error_deg",
    "eccentricity_error_exact_deg",
    "eccentricity_error_small_deg",
    "error_events",
    "error_statistics",
    "estimate_delay",
    "find_error_events",
    "find_glitches",
    "find_stuck",
    "fit_correction",
    "fit_correction_arrays",
    "fit_eccentricity",
    "hysteresis_loops",
    "jmin_from_y2_mm",
    "min_samples",
    "minimum_backlash_mm",
    "motion_profile",
    "reference_window",
    "remove_eccentricity",
    "screen_channel",
    "screen_counts",
    "segment_motion",
    "separate_errors",
    "simulate_log",
    "tpoint_terms",
    "unwrap_counts",
]


def __dir__() -> list[str]:
    """The public names only (``dir()`` of the module): its ``__all__``."""
    return sorted(__all__)
