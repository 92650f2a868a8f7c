"""Encoder figures: callable from the API on the typed results, titled, units on every axis."""

from __future__ import annotations

import re

import pytest

import antenna_metrology as am
from antenna_metrology.encoders import (
    EncoderSet,
    MechanismTwin,
    analyze_log,
    compare_runs,
    fit_correction,
    simulate_log,
)

pytest.importorskip("matplotlib")
from antenna_metrology.report import encoders as rep

UNIT = re.compile(r"\([^)]*\)|\[[^\]]*\]")


@pytest.fixture(scope="module")
def results():
    enc = EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)
    runs = {
        d: analyze_log(simulate_log(enc, MechanismTwin(drive=d))[0], enc)
        for d in ("single", "dual")
    }
    return runs["dual"], fit_correction(runs["dual"]), compare_runs(runs, "single")


def _check(fig, path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    axes = fig.get_axes()
    assert axes
    for ax in axes:
        assert ax.get_title() or fig._suptitle is not None
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            assert UNIT.search(label), f"axis label without a unit: {label!r}"


@pytest.mark.parametrize("name", ["plot_errors", "plot_hysteresis", "plot_statistics"])
def test_analysis_figures(results, name, tmp_path):
    path = tmp_path / f"{name}.png"
    fig = getattr(rep, name)(results[0], path=path)
    _check(fig, path)


def test_correction_and_comparison_figures(results, tmp_path):
    an, cm, table = results
    _check(rep.plot_correction(cm, an, path=tmp_path / "c.png"), tmp_path / "c.png")
    _check(rep.plot_comparison(table, path=tmp_path / "r.png"), tmp_path / "r.png")
    fig = rep.plot_correction(cm)  # no path: nothing written, the figure returned
    assert len(fig.get_axes()) == 1


def test_html_report(results, tmp_path):
    p = rep.write_report(results[0], tmp_path / "r.html", title="dual <drive>")
    text = p.read_text()
    assert text.count("data:image/png;base64") == 3 and "dual &lt;drive&gt;" in text


def test_issues_are_marked_and_both_directions_drawn(tmp_path):
    import numpy as np

    enc = EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)
    cols, _ = simulate_log(enc, MechanismTwin(), seed=2)
    cols["c_counts"] = cols["c_counts"].copy()
    cols["c_counts"][3000:3200] += 50_000
    an = analyze_log(cols, enc)
    (issue,) = an.issues
    ax = rep.plot_errors(an).get_axes()[0]
    # the glitch's time span shaded: one patch from its start to its end (s)
    assert len(ax.patches) == 1
    (p,) = ax.patches
    if hasattr(p, "get_width"):  # matplotlib >= 3.9: a Rectangle
        xs = np.array([p.get_x(), p.get_x() + p.get_width()])
    else:  # a Polygon
        xs = np.asarray(p.get_xy())[:, 0]
    assert (xs.min(), xs.max()) == pytest.approx((issue.start_s, issue.end_s))
    fig = rep.plot_hysteresis(an)
    axes = fig.get_axes()
    assert len(axes) == 3 * len(an.errors_deg)  # up | down | half-difference per error
    for ax_up, ax_down in (axes[0:2], axes[3:5]):
        # each direction in its own panel, the other's mean dashed beside it
        for a in (ax_up, ax_down):
            labels = [ln.get_label() for ln in a.get_lines()]
            assert any("pitch-up" in x for x in labels) and any("pitch-down" in x for x in labels)
        assert "pitch-up" in ax_up.get_title() and "pitch-down" in ax_down.get_title()
    # the bearing (about 227 arcsec max) is drawn in arcsec
    assert axes[3].get_ylabel() == "bearing (arcsec)"
