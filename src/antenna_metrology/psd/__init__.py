"""Optical chain: laser beams, position-sensitive detectors, subreflector pose.

Lin et al. 2022 (``shared/seeds/000_*``; docs/psd.md): the measurement model
and its Jacobian (``model``), beam calibration (``calibration``), the
all-solution spot reconstruction of Eq. 6-11 (``reconstruct``), the pose
solvers (``solve``), the Cramer-Rao bound (``crlb``), the simulator
(``simulate``), array design (``design``) and the paper's set-ups
(``validation``).
"""

from __future__ import annotations

from .geometry import beam_lines, intersect_lines_with_plane, spots_on_detector

__all__ = ["beam_lines", "intersect_lines_with_plane", "spots_on_detector"]
