"""The FBG fault matrix at a small number of trials (targets of issue 10)."""

from __future__ import annotations

from antenna_metrology.twin.faults_fbg import fault_matrix


def test_fault_matrix_targets():
    rows = {c.fault: c for c in fault_matrix(trials=4, seed=1)}
    # with two redundant gratings per leg every fault class meets the target
    # (>= 95 % of the trials beyond 5 sigma detected); observed 100 % (drift 100 %)
    for fault in ("spike", "step", "bias", "stuck", "drift", "lost", "temperature"):
        assert rows[fault].meets_target, rows[fault]
    # a constant calibration bias (review finding: 5-9 sigma with every leg ok)
    # is caught by the run chi2; every faulty frame flagged (observed 100 %)
    assert rows["bias"].detected_fraction == 1.0
    # a wrong thermometer: the leg refused, never a healthy grating excluded
    # (before the fix: leg*-g excluded in every frame, counted as detected)
    assert rows["temperature"].detected_fraction == 1.0
    assert "a grating wrongly excluded in 0.0 %" in rows["temperature"].how
    # false alarms on clean data: chi2 at p = 1e-4 on 4 legs, Hampel at 6 sigma:
    # expected 0.04 % of frames from the chi2; 36 frames here, so at most one
    assert rows["clean"].detected_fraction <= 1 / 36 + 1e-12
    assert rows["clean-no-redundancy"].detected_fraction <= 1 / 36 + 1e-12
    # without redundancy a stuck or drifting grating is undetectable (the fit is exact)
    assert not rows["stuck-no-redundancy"].meets_target
    assert rows["stuck-no-redundancy"].worst_undetected_sigma > 5
    assert rows["lost-no-redundancy"].meets_target
    assert rows["bias-no-redundancy"].undetectable
