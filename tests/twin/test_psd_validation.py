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
    # 0.005 mm and 0.0005 deg one sigma on every DOF over the whole range,
    # verified on the 64 corners + 10 000 seeded random poses with a 1 mm spot
    # radius of edge margin. The full search (antmet psd design) starts at 2 deg;
    # every 2 deg layout fails (z, tilts), so the search is started at 5 deg here
    # to keep the test short (docs/psd.md gives the whole table).
    spec = DesignSpec(inclinations_deg=(5.0,))
    assert spec.n_samples - 64 >= 10_000 and spec.spot_radius_mm == 1.0
    res = design_array(spec)
    assert isinstance(res, DesignResult) and res.met
    c = res.chosen
    assert c.samples >= 10_064 and c.covered_fraction == 1.0 and c.plan_misses == 0
    assert c.min_spots_per_detector >= spec.min_beams
    assert max(c.worst_sigma[k] for k in ("x_mm", "y_mm", "z_mm")) <= spec.target_sigma_mm
    assert max(c.worst_sigma[k] for k in ("rx_deg", "ry_deg", "rz_deg")) <= spec.target_sigma_deg
    # 3 detectors at 5 deg leave 0.17 % of the range with a tilt sigma above
    # 0.0005 deg: the first layout covering all of it has 4 detectors (docs/psd.md)
    assert res.tried[0].n_detectors == 3 and 0.99 < res.tried[0].covered_fraction < 1.0
    assert (c.n_detectors, c.inclination_deg, c.beams) == (4, 5.0, 196)
    assert res.as_dict()["chosen"]["beams"] == 196
    assert len(res.layout.beam_names) == 196
    # timing: each PSD fires at most 9 planned beams per pose, 10 kHz readings
    assert c.readings_per_psd_per_pose == 9
    assert c.pose_rate_hz == spec.psd_reading_rate_hz / 9 >= spec.pose_rate_hz


def test_design_refuses_a_pose_rate_the_psds_cannot_read():
    # 9 readings per PSD per pose at 1 kHz give 111 poses/s < 200 required
    spec = DesignSpec(
        inclinations_deg=(5.0,),
        n_detectors=(4,),
        n_samples=500,
        psd_reading_rate_hz=1000.0,
        pose_rate_hz=200.0,
    )
    res = design_array(spec)
    assert not res.met and res.chosen.pose_rate_hz < 200.0


def test_untilted_array_cannot_see_z():
    spec = DesignSpec(n_samples=64)
    ev = evaluate_layout(build_layout(spec, 4, 0.0), spec)
    assert ev.coverage_ok and not ev.meets_target
    assert not np.isfinite(ev.worst_sigma["z_mm"]) or ev.worst_sigma["z_mm"] > 1.0
