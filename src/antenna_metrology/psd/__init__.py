"""Optical chain: laser beams, position-sensitive detectors, subreflector pose.

Lin et al. 2022 (docs/psd.md). A notebook session::

    import antenna_metrology as am
    from antenna_metrology import psd

    layout = psd.Layout.from_config(am.load_example("telescope-110m").psd)
    spots = psd.simulate_spots(layout, poses, t_s)          # spots-table columns
    result = psd.solve_poses(layout, psd.SpotFrames.from_columns(layout, spots))
    bound = psd.crlb(layout, layout.body_nominal)

Modules: the one forward model and its Jacobian (``model``: :class:`Layout`),
the spots table as frames (``data``), beam calibration (``calibration``), the
all-solution reconstruction of Eq. 6-11 (``reconstruct``) and the candidate
poses from it (``candidates``), the Levenberg-Marquardt (``lm``, compiled in
``_kernel``), the solvers (``solve``), chunked processing (``batch``), the
Cramer-Rao bound (``crlb``), the simulator (``simulate``) and array design
(``design``).
"""

from .batch import PoseProcessor, RunSummary, solve_chunked
from .calibration import BeamFit, fit_beam, fit_beams
from .crlb import Bound, crlb
from .data import SpotFrames, spots_to_frames
from .design import (
    DesignResult,
    DesignSpec,
    LayoutEvaluation,
    build_layout,
    design_array,
    evaluate_layout,
)
from .model import Layout, relative_poses, unit_direction
from .reconstruct import SpotSolutions, reconstruct_three
from .simulate import simulate_spots
from .solve import METHODS, PoseResult, solve_poses

__all__ = [
    "METHODS",
    "BeamFit",
    "Bound",
    "DesignResult",
    "DesignSpec",
    "Layout",
    "LayoutEvaluation",
    "PoseProcessor",
    "PoseResult",
    "RunSummary",
    "SpotFrames",
    "SpotSolutions",
    "build_layout",
    "crlb",
    "design_array",
    "evaluate_layout",
    "fit_beam",
    "fit_beams",
    "reconstruct_three",
    "relative_poses",
    "simulate_spots",
    "solve_chunked",
    "solve_poses",
    "spots_to_frames",
    "unit_direction",
]

#: Submodules a user may import (``from antenna_metrology.psd import design``).
_SUBMODULES = (
    "batch",
    "calibration",
    "candidates",
    "crlb",
    "data",
    "design",
    "lm",
    "model",
    "reconstruct",
    "simulate",
    "solve",
)


def __dir__() -> list[str]:
    """The public names and the submodules (no internals)."""
    return sorted({*__all__, *_SUBMODULES})
