"""The fault matrix: sensor faults injected into the twin, per chain (docs/faults.md).

Each chain's module (``twin/faults_psd.py``, ``twin/faults_fbg.py``,
``twin/faults_encoders.py``) injects every fault class a real sensor of that
chain can have into the twin's readings, runs the chain as a user would, and
reports one :class:`FaultCase` per class, plus a ``clean`` row on the same data
without a fault (the false-alarm rate). ``bench/faults.py`` prints them all.

The targets (issue 10): at least 95 % of the trials whose fault moves the
estimate by more than 5 sigma are detected, and at most 1 % of clean samples are
flagged. A fault whose effect stays below 5 sigma may go undetected; the worst
such effect is reported, so that "undetected" is always a bounded number.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..results import Result

__all__ = ["SIGNIFICANT_SIGMA", "FaultCase"]

#: An undetected fault is a failure only if it moves the estimate by more than this (sigma).
SIGNIFICANT_SIGMA = 5.0


@dataclass
class FaultCase(Result):
    """One fault class of one chain, over seeded trials in the twin.

    Attributes
    ----------
    chain : str
        ``"psd"``, ``"fbg"``, ``"encoders"`` or ``"hexapod"``.
    fault : str
        The class (``"clean"`` for the false-alarm row), e.g. ``"stuck"``,
        ``"spike"``, ``"step"``, ``"drift"``, ``"bit-flip"``, ``"lost"``, ``"outlier"``,
        ``"units"``.
    description : str
        What was injected, with its size and units.
    trials : int
        Samples or frames with the fault (clean: without).
    detected_fraction : float
        Fraction of the trials flagged (clean: the false-alarm rate).
    significant_trials : int
        Trials whose fault would move the estimate by more than
        :data:`SIGNIFICANT_SIGMA` sigma had it gone unflagged.
    detected_significant_fraction : float or None
        Fraction of those flagged (None when there are none); the target is >= 0.95.
    worst_undetected_sigma : float or None
        Largest effect on the estimate of an unflagged faulty trial, in units of
        the estimate's own sigma (None when every trial was flagged).
    how : str
        What flags it (status, check) or why it cannot be detected.
    undetectable : str or None
        Set when the set-up cannot detect this fault by construction (e.g. six
        gratings on a leg fit any strain exactly): the reason. Such a row does not
        meet the target, and says why.
    """

    chain: str
    fault: str
    description: str
    trials: int
    detected_fraction: float
    significant_trials: int
    detected_significant_fraction: float | None
    worst_undetected_sigma: float | None
    how: str
    undetectable: str | None = None

    @property
    def meets_target(self) -> bool:
        """Detection >= 95 % of significant trials (a fault row), or <= 1 % false alarms (clean)."""
        if self.fault == "clean":
            return self.detected_fraction <= 0.01
        return (
            self.detected_significant_fraction is None or self.detected_significant_fraction >= 0.95
        )
