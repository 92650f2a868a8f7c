"""Stewart-platform compensation of the subreflector (Zhao et al. 2019, Appendix A).

A notebook session::

    import antenna_metrology as am
    from antenna_metrology import hexapod

    hx = hexapod.Hexapod.from_config(am.load_example("seed-hexapod-lab").hexapod)
    cmd = hx.command([1.0, 0.0, 0.0, 0.0, 0.0, 0.5], relative=True)   # IK, limits
    cmd.lengths_mm                                                    # (6,) mm, None if refused
    hx.solve_pose(cmd.lengths_mm).subreflector2platform               # FK back
    hexapod.workspace(hx).ranges["z_mm"]                              # (min, max) mm

Plots: :func:`antenna_metrology.report.hexapod.plot_workspace`,
:func:`antenna_metrology.report.hexapod.plot_strut_lengths`.
"""

from .commander import CommandStep, StrutCommander
from .kinematics import (
    LIMITS,
    FKResult,
    Hexapod,
    LimitCheck,
    NearestReachable,
    PoseSolution,
    StrutCommand,
    Violation,
    Workspace,
    command_from_measured_subreflector,
    compensate,
    compensate_measured,
    compensation_command,
    workspace,
)

__all__ = [
    "LIMITS",
    "CommandStep",
    "FKResult",
    "Hexapod",
    "LimitCheck",
    "NearestReachable",
    "PoseSolution",
    "StrutCommand",
    "StrutCommander",
    "Violation",
    "Workspace",
    "command_from_measured_subreflector",
    "compensate",
    "compensate_measured",
    "compensation_command",
    "workspace",
]


def __dir__() -> list[str]:
    """The public names only (``dir()`` of the module): its ``__all__``."""
    return sorted(__all__)
