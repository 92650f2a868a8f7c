"""The encoders' fault matrix at a few trials: every class found when it matters, no false alarm."""

from __future__ import annotations

from antenna_metrology.twin.faults import FaultCase
from antenna_metrology.twin.faults_encoders import CHANNELS_TESTED, FAULTS, fault_matrix


def test_fault_matrix_meets_the_targets():
    rows = fault_matrix(trials=6, seed=1)
    assert all(isinstance(r, FaultCase) and r.chain == "encoders" for r in rows)
    names = [r.fault for r in rows]
    want = ["clean"] + [
        f"{f} ({c.upper()})" if f != "lost" else "lost"
        for f in FAULTS
        for c in (CHANNELS_TESTED if f != "lost" else ("d",))
    ]
    assert names == want
    clean = rows[0]
    # <= 1 % false alarms: 0 of 6 clean logs (0 of 300 in a longer run, docs/encoders.md)
    assert clean.detected_fraction == 0.0 and clean.meets_target
    for r in rows[1:]:
        assert r.trials == 6
        # >= 95 % of the trials whose fault would move a statistic by more than
        # 5 sigma (one count of the pair) are detected: 100 % in this run
        assert r.meets_target, r
        if r.worst_undetected_sigma is not None:
            assert r.worst_undetected_sigma <= 5.0, r
    # the faults the issue lists are significant and found
    by = {r.fault: r for r in rows}
    for f in ("bit-flip (D)", "glitch (C)", "slip (A)", "slip (D)"):
        assert by[f].significant_trials >= 1 and by[f].detected_significant_fraction == 1.0
    assert by["lost"].detected_fraction == 1.0
