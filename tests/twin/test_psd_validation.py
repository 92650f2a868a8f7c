"""The paper's set-ups reproduced (docs/psd.md) and the array design."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.psd import (
    DesignResult,
    DesignSpec,
    build_layout,
    design_array,
    evaluate_layout,
)
from antenna_metrology.twin.psd_validation import (
    ExperimentResult,
    Table2Result,
    experiment_protocol,
    table2_case,
)


def test_table2_case():
    t = table2_case()
    assert isinstance(t, Table2Result)
    # exact methods to round-off, the paper's linearisation at the 1e-3 level
    for m in ("rigid", "ml"):
        assert max(abs(v) for v in t[m].error.values()) < 1e-6
        assert len(t[m].alternatives) == 3  # four solutions face the beams
        assert t[m].status == "ambiguous"
    # the paper's Table 3 angles, 2.9968, 1.9996, 3.9547 deg, to its printed digits
    np.testing.assert_allclose(t.paper.pose[3:], [2.9968, 1.9996, 3.9547], atol=0.5e-4)
    assert 1e-3 < abs(t.paper.error["rz_deg"]) < 0.1
    # rotations about in-plane axes are barely observable in this geometry:
    # a 1 um spot noise gives degrees of uncertainty at the displaced pose
    # (docs/psd.md prints 5.0 and 8.7 deg: two digits, hence 1 %)
    np.testing.assert_allclose(t.crlb_1um.sigma_deg[:2], [5.0, 8.7], rtol=0.01)
    doc = t.as_dict()
    assert set(doc) == {"truth", "paper", "rigid", "ml", "crlb_1um"}
    assert doc["crlb_1um"]["sigma"]["rx_deg"] == pytest.approx(t.crlb_1um.sigma[3])
    assert doc["ml"]["error"] == t.ml.error


@pytest.fixture(scope="module")
def experiment():
    return experiment_protocol(repeats=10, seed=4)


def test_experiment_rotations_are_not_observable(experiment):
    assert isinstance(experiment, ExperimentResult)
    # the paper claims 0.37 deg rotation RMS; the geometry of Eq. 18-20 bounds
    # rx, ry to tens of degrees at 1 um noise, and the free solvers err by degrees
    assert experiment.crlb.sigma_deg[1] > 10.0
    assert experiment["tls-lines/ml"].rms["rx_deg"] > 0.37


def test_experiment_translation_with_rotation_held(experiment):
    # with the (non-rotating) stage's rotations held at zero the translation is
    # fine: micrometres in x, y and about 10-20 um along the beams (z), the
    # order of the paper's 0.014 mm
    r = experiment["tls-lines/ml-no-rotation"].rms
    assert r["x_mm"] < 0.002 and r["y_mm"] < 0.002
    assert 0.005 < r["z_mm"] < 0.03
    assert experiment["tls-lines/ml-no-rotation"].statuses == {"ok": 100}
    doc = experiment.as_dict()
    assert doc["tls-lines/ml-no-rotation"]["statuses"] == {"ok": 100}
    assert doc["repeats"] == 10 and doc["crlb"]["sigma"]["ry_deg"] > 10.0


def test_design_meets_issue_target():
    # +-5 mm / +-0.1 deg at 6 m, 1 um spot noise, 10 x 10 mm detectors:
    # 0.005 mm and 0.0005 deg one sigma on every DOF over the whole range
    spec = DesignSpec()
    res = design_array(spec)
    assert isinstance(res, DesignResult) and res.met
    c = res.chosen
    assert c.min_spots_per_detector >= spec.min_beams
    assert max(c.worst_sigma[k] for k in ("x_mm", "y_mm", "z_mm")) <= spec.target_sigma_mm
    assert max(c.worst_sigma[k] for k in ("rx_deg", "ry_deg", "rz_deg")) <= spec.target_sigma_deg
    # docs/psd.md: 3 detectors, 5 deg, 108 beams
    assert (c.n_detectors, c.inclination_deg, c.beams) == (3, 5.0, 108)
    assert res.as_dict()["chosen"]["beams"] == 108
    assert len(res.layout.beam_names) == 108


def test_untilted_array_cannot_see_z():
    spec = DesignSpec(n_samples=64)
    ev = evaluate_layout(build_layout(spec, 4, 0.0), spec)
    assert ev.coverage_ok and not ev.meets_target
    assert not np.isfinite(ev.worst_sigma["z_mm"]) or ev.worst_sigma["z_mm"] > 1.0
