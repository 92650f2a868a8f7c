"""The PSD fault matrix meets the issue-10 targets on a small seeded run."""

from __future__ import annotations

from antenna_metrology.twin.faults import SIGNIFICANT_SIGMA, FaultCase
from antenna_metrology.twin.faults_psd import fault_matrix


def test_fault_matrix_meets_targets():
    cases = fault_matrix(trials=200, seed=3)
    assert all(isinstance(c, FaultCase) and c.chain == "psd" for c in cases)
    names = [c.fault for c in cases]
    assert names == ["clean", "outlier", "units", "outside", "stuck", "lost", "bit-flip"]
    by = {c.fault: c for c in cases}
    # clean: poor-fit at p < 1e-3 flags 1e-3 of the frames on average; with 200
    # frames more than 2 (1 %) has probability 1e-3 (observed 0)
    assert by["clean"].detected_fraction <= 0.01
    for c in cases:
        assert c.meets_target, c
        if c.worst_undetected_sigma is not None:
            # whatever goes undetected moves the estimate by less than 5 sigma
            assert c.worst_undetected_sigma < SIGNIFICANT_SIGMA, c
    # a 20 um outlier is 20 sigma of a spot: every trial is significant and caught
    assert by["outlier"].significant_trials == 200 and by["outlier"].detected_fraction == 1.0
    assert by["units"].detected_fraction == 1.0 and by["outside"].detected_fraction == 1.0
    # a lost spot biases nothing: none significant, every one visible in n_spots
    assert by["lost"].significant_trials == 0 and by["lost"].detected_fraction == 1.0
    assert by["clean"].as_dict()["chain"] == "psd"
