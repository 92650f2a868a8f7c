"""Stewart-platform compensation of the subreflector (Zhao et al. 2019, Appendix A)."""

from __future__ import annotations

from .kinematics import (
    FKResult,
    Hexapod,
    LimitCheck,
    command_from_measured_subreflector,
    compensation_command,
    workspace,
)

__all__ = [
    "FKResult",
    "Hexapod",
    "LimitCheck",
    "command_from_measured_subreflector",
    "compensation_command",
    "workspace",
]
