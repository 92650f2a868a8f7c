"""The twin's pointing budget and the gravity terms from the metrology (issue 16, items 2, 4).

Independent checks: the propagated one-sigma against the scatter of the twin's own noisy
realisations (the truth is known), the gravity terms' prediction against the twin's truth
at elevations they were not fitted on, and the budget's arithmetic.
"""

from __future__ import annotations

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.encoders import EncoderSet, MechanismTwin
from antenna_metrology.errors import ConfigError, ShapeError
from antenna_metrology.pointing import (
    DualReflector,
    PointingBudget,
    axis_contribution,
    pointing_loss_pct,
    subreflector_contribution,
)
from antenna_metrology.twin.pointing_budget import (
    TERMS,
    budget_report,
    gravity_terms,
    pointing_budget,
)


@pytest.fixture(scope="module")
def cfg():
    return am.load_example("telescope-110m")


def test_propagated_sigma_matches_the_scatter(cfg):
    # after the FBG correction the residual *is* the FBG's measurement error, so its
    # pointing over noisy realisations must scatter by the propagated sigma
    z = []
    for seed in range(4):
        b = pointing_budget(
            cfg.model_copy(update={"encoders": None, "psd": None}), [10, 40, 70], seed=seed
        )
        c = b.contribution(TERMS["after_fbg"])
        z += list(c.xel_arcsec / c.sigma_xel_arcsec) + list(c.el_arcsec / c.sigma_el_arcsec)
    rms = float(np.sqrt(np.mean(np.square(z))))
    # 24 normalised values: RMS 1 within about 3 x 0.14 (chi2 with 24 dof); observed 0.90
    assert 0.6 < rms < 1.45, rms


def test_budget_on_the_twin(cfg):
    b = pointing_budget(cfg, np.arange(0.0, 91.0, 15.0), seed=0)
    assert list(b.elevation_deg) == [90, 75, 60, 45, 30, 15, 0]
    truth = b.contribution(TERMS["truth"])
    fbg = b.contribution(TERMS["fbg"])
    # the FBG sees the sag within its sigma (6 sigma: one realisation, 7 elevations)
    assert np.all(np.abs(fbg.el_arcsec - truth.el_arcsec) < 6 * fbg.sigma_el_arcsec)
    # the sag is zero at the zenith (the twin's reference) and grows monotonically to tens
    # of arcsec at the horizon (51.6 arcsec here); the symmetric structure gives no
    # cross-elevation offset
    assert abs(truth.el_arcsec[0]) < 1e-6 and abs(truth.el_arcsec[-1]) > 10
    assert np.all(np.diff(np.abs(truth.el_arcsec)) > 0)
    assert np.all(np.abs(truth.xel_arcsec) < 1e-3)
    after, before = b.totals["after"], b.totals["before"]
    assert np.all(after["radial_arcsec"][1:] < before["radial_arcsec"][1:])
    # FBG + PSD: the PSD's sigma (0.34 arcsec here) is far below the FBG's (4.3)
    both = b.contribution(TERMS["after_both"])
    assert np.nanmax(both.sigma_el_arcsec) < 0.2 * np.nanmin(
        b.contribution(TERMS["after_fbg"]).sigma_el_arcsec
    )
    doc = b.as_dict()
    assert set(doc["totals"]) == {"before", "after"} and doc["requirement_arcsec"] == 2.5
    assert len(b.rows()) == 7 * len(b.contributions)
    assert "requirement 2.5 arcsec" in b.summary_lines()[1]


def test_budget_arithmetic():
    o = DualReflector("gregorian", 30000.0, 100000.0, -12.83, 24500.0)
    d = np.array([[1.0, 0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0]])
    sub = subreflector_contribution(o, "sub", "after", d, np.diag([0.01, 0.04, 0, 0, 0, 0]))
    s = o.ray_trace_sensitivity().column("sub_x_mm")[0]
    assert sub.xel_arcsec[0] == pytest.approx(s, rel=1e-3)
    # linear propagation: sigma_x = |S| 0.1 mm, sigma_y = |S| 0.2 mm
    assert sub.sigma_xel_arcsec[0] == pytest.approx(abs(s) * 0.1, rel=1e-6)
    assert sub.sigma_el_arcsec[0] == pytest.approx(abs(s) * 0.2, rel=1e-6)
    ax = axis_contribution("axis", "after", [3.0, -1.0], [0.5, 0.5])
    b = PointingBudget(
        np.array([60.0, 30.0]),
        np.array([30.0, 60.0]),
        [sub, ax],
        {"after": ["sub", "axis"]},
        2.5,
        10.0,
        100.0,
    )
    t = b.totals["after"]
    assert t["el_arcsec"] == pytest.approx(sub.el_arcsec + np.array([3.0, -1.0]))
    assert t["sigma_el_arcsec"] == pytest.approx(np.hypot(sub.sigma_el_arcsec, 0.5))
    assert pointing_loss_pct(50.0, 100.0) == pytest.approx(50.0)  # half power at HPBW / 2
    with pytest.raises(ShapeError):
        subreflector_contribution(o, "x", "after", np.zeros(6))
    with pytest.raises(ConfigError, match="optics"):
        pointing_budget(am.load_example("seed-lab-compensation"), [10])


def test_the_budget_does_not_depend_on_where_the_optics_frame_turns_the_subreflector(cfg):
    """The chains' subreflector poses turn about the hexapod frame's origin; the optics
    turns a pose about [optics] subreflector_origin_z_mm. The same motion re-expressed
    about either point must give the same pointing (before the re-expression the sag at
    the horizon was 551, 386 or -52 arcsec depending on that setting)."""
    pitch = np.array([0.0, 45.0, 90.0])
    ref = pointing_budget(cfg, pitch, seed=0)
    for z in (25048.48, 30000.0, 36000.0, 44000.0):
        other = cfg.model_copy(
            update={"optics": cfg.optics.model_copy(update={"subreflector_origin_z_mm": z})}
        )
        b = pointing_budget(other, pitch, seed=0)
        for name in (TERMS["truth"], TERMS["fbg"], TERMS["after_fbg"]):
            a, c = ref.contribution(name), b.contribution(name)
            # the same rigid motion: equal to the rotation matrices' round-off (1e-9 arcsec)
            np.testing.assert_allclose(c.el_arcsec, a.el_arcsec, atol=1e-6)
            # first-order sigma through the ray trace's finite-difference sensitivities,
            # taken about each pivot: equal to their step's error (observed 1e-4 relative)
            np.testing.assert_allclose(c.sigma_el_arcsec, a.sigma_el_arcsec, rtol=1e-3)


def test_repivot_moves_every_point_alike():
    from antenna_metrology.frames import rotation_from_euler_deg
    from antenna_metrology.pointing.budget import repivot

    d = np.array([[0.3, -0.2, 0.1, 0.05, -0.4, 0.2]])
    e = repivot(d, 25000.0, 36000.0)
    r = rotation_from_euler_deg(d[0, 3:])
    for x in ([0, 0, 36000.0], [500.0, -200.0, 30000.0]):
        x = np.asarray(x)
        a, p = np.array([0, 0, 25000.0]), np.array([0, 0, 36000.0])
        moved_a = a + r @ (x - a) + d[0, :3]
        moved_p = p + r @ (x - p) + e[0, :3]
        np.testing.assert_allclose(moved_p, moved_a, atol=1e-9)  # mm, round-off at 36 m


def test_gravity_terms_predict_unseen_elevations(cfg):
    z = []
    # the correction of a linear-elastic sag s(el) = S cos el: P8 = -S, with S the twin's
    # true sag at the horizon (the budget's truth term)
    sag0 = pointing_budget(cfg, np.array([90.0]), seed=0).contribution(TERMS["truth"]).el_arcsec[0]
    for seed in range(3):
        g = gravity_terms(cfg, [0, 20, 40, 60, 80], [10, 30, 50, 70], seed=seed)
        z += list(g.normalised_error)
        assert g.model.values_arcsec["P8"] == pytest.approx(
            -sag0, abs=5 * g.model.sigma_arcsec["P8"]
        )
        # IE is not separated from the gravity terms over this arc (P11: -0.990 with the
        # FBG's model error in the weights; P8 too, -0.964, with the read-out noise only)
        assert any("does not separate P7 (IE)" in w for w in g.model.warnings)
    z = np.asarray(z)
    # within their sigma: every |z| < 3 (12 values) and the RMS of order 1 (observed 1.05)
    assert np.all(np.abs(z) < 3.0), z
    assert 0.4 < float(np.sqrt(np.mean(z**2))) < 1.8


def test_budget_report_for_the_demo(cfg):
    lines = budget_report(cfg, [10, 50])
    assert len(lines) == 2
    assert lines[0].startswith("pointing before correction") and "NOT met" in lines[0]
    assert lines[1].startswith("pointing after correction") and "requirement 2.5 arcsec" in lines[1]


# ---- the new-user review of issue 16 (each failed before its fix)


def test_review_radial_sigma_is_two_dimensional():
    # before: the sigma was projected on the offset's direction, (x sx, y sy)/r: at a
    # small offset along x with a large sigma_el it came out near sigma_xel only
    sub = axis_contribution("a", "after", [0.0], [2.0])
    sub.xel_arcsec, sub.sigma_xel_arcsec = np.array([0.3]), np.array([0.34])
    b = PointingBudget(np.array([45.0]), np.array([45.0]), [sub], {"after": ["a"]}, 2.5, 10, 1)
    t = b.totals["after"]
    # hypot(0.34, 2.0) = 2.029 (the 2-D one-sigma), not the projection 0.34
    assert t["sigma_radial_arcsec"][0] == pytest.approx(np.hypot(0.34, 2.0), rel=1e-12)
    # 0.3 meets 2.5 but 0.3 + 2.03 = 2.33 too: yes; with a 2.1 requirement it is not shown
    assert t["verdict"] == ["yes"] and bool(t["meets_requirement"][0])
    b2 = PointingBudget(np.array([45.0]), np.array([45.0]), [sub], {"after": ["a"]}, 2.1, 10, 1)
    assert b2.totals["after"]["verdict"] == ["not shown at one sigma"]
    assert not b2.totals["after"]["meets_requirement"][0]
    assert "not at one sigma" in b2.summary_lines()[0]


def test_review_direction_dependent_axis_term_in_the_budget(cfg):
    b = pointing_budget(cfg.model_copy(update={"psd": None}), [45.0], seed=0)
    d = b.contribution(TERMS["axis_dir"])
    assert d.direction_dependent and d.stage == "both"
    # the dual-drive log's up-minus-down half of the bearing error D - C, from the twin's
    # law in the configuration ([encoders.twin]): e = amp s^q on the way up and
    # e (1 + h 4 s (1 - s)) on the way down, so (up - down) / 2 = -amp s^q h 2 s (1 - s);
    # at 45 deg on the telescope (amp 3 arcsec) -0.051 arcsec (observed -0.0508; with the
    # seed lab's law, 186 arcsec, it was of arcsec order). 5 %: the 1-deg table, the
    # count noise and D's eccentricity (0.3 arcsec on the 7 m ring, the same both ways).
    enc = EncoderSet.from_config(cfg.encoders)
    tw = MechanismTwin(drive="dual")
    law = tw.laws(enc)
    lo, hi = enc.elevation_range_deg
    s_ = (45.0 - lo) / (hi - lo)
    want = (
        -law["amp_bearing_deg"] * 3600 * s_ ** law["q_bearing"] * tw.hysteresis * 2 * s_ * (1 - s_)
    )
    assert float(d.el_arcsec[0]) == pytest.approx(want, rel=0.05)
    for stage in ("before", "after"):
        assert TERMS["axis_dir"] in b.total_terms[stage]
    # added in the worse direction: |total el| = |sum of the others| + |d|
    others = sum(
        b.contribution(n).el_arcsec[0] for n in b.total_terms["after"] if n != TERMS["axis_dir"]
    )
    assert abs(b.totals["after"]["el_arcsec"][0]) == pytest.approx(
        abs(others) + abs(d.el_arcsec[0]), rel=1e-12
    )
    assert any("direction-dependent" in n for n in b.notes)


def test_review_budget_warns_outside_the_encoders_arc(cfg):
    b = pointing_budget(cfg.model_copy(update={"psd": None}), [0.0, 90.0], seed=0)
    assert len(b.warnings) == 1 and "elevation 0 deg" in b.warnings[0]
    assert "5-90 deg" in b.warnings[0]


def test_review_degenerate_fit_refused():
    from antenna_metrology.errors import InputError
    from antenna_metrology.pointing import fit_elevation_terms

    el = np.full(12, 50.0)
    with pytest.raises(InputError, match="3 distinct elevations"):
        fit_elevation_terms(el, np.zeros(12), np.ones(12))
    el = np.repeat([49.0, 50.0, 51.0], 4)
    with pytest.raises(InputError, match="condition number"):
        fit_elevation_terms(el, np.zeros(12), np.ones(12))


def test_review_plot_single_elevation_and_fixed_colours(cfg, tmp_path):
    pytest.importorskip("matplotlib")
    from antenna_metrology.report.pointing import TERM_COLOURS, plot_budget

    b = pointing_budget(cfg, [45.0], seed=0)
    fig = plot_budget(b)
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    # totals visible at one elevation: a marker, not a zero-length line
    assert lines["total after"].get_marker() not in (None, "", "None")
    # the same term keeps its colour with and without the PSD row; never the red
    b2 = pointing_budget(cfg.model_copy(update={"psd": None}), [45.0], seed=0)
    l2 = {ln.get_label(): ln for ln in plot_budget(b2).axes[0].get_lines()}
    key = f"{TERMS['axis_after']} [after]"
    assert lines[key].get_color() == l2[key].get_color() == TERM_COLOURS[TERMS["axis_after"]]
    red = lines["requirement"].get_color()
    assert all(ln.get_color() != red for k, ln in lines.items() if k != "requirement")
    # the legend sits outside the axes (below them)
    assert ax.get_legend().get_bbox_to_anchor().y0 < ax.get_window_extent().y0


def test_a_budget_without_encoders_says_the_axis_is_left_out():
    # review 5: "requirement met" with no axis row and no word about it
    import tomllib

    from antenna_metrology.config import example_text, parse_config

    doc = tomllib.loads(example_text("telescope-110m"))
    del doc["encoders"]
    b = pointing_budget(parse_config(doc), np.array([45.0]))
    assert any("not in this budget" in w for w in b.warnings)
    assert not any(c.name.startswith("elevation axis") for c in b.contributions)
