"""Optical chain: laser beams, position-sensitive detectors, subreflector pose.

Lin et al. 2022 (``shared/seeds/000_*``). This package so far holds the beam
and detector geometry (the forward model); the calibration, reconstruction and
pose solvers arrive with their issue.
"""

from __future__ import annotations

from .geometry import beam_lines, intersect_lines_with_plane, spots_on_detector

__all__ = ["beam_lines", "intersect_lines_with_plane", "spots_on_detector"]
