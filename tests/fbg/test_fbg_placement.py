"""Sensor placement (Zhao et al. Sec. 2.3), checked against a strain map built here.

The map is written out again from Eq. 8 and Eq. 12 (not through
``LegModel.sensor_matrix``), so a slip in either shows up as a mismatch.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from antenna_metrology import fbg as F

#: Table 1's layout: the condition number docs/fbg.md prints (4.32).
TABLE1_CONDITION = 4.32


def _strain_map(layout, length_mm, radius_mm, nu, m_mm2):
    """Rows d eps / d(a1..a6) for (x_frac, theta_deg, beta_deg) sensors (Eq. 8 with Eq. 12):
    eps = (c^2 - nu s^2)(a1 + R sin(th)(a2 x + a4) + R cos(th)(a3 x + a5))
          + s c (cos(th) m a2 - sin(th) m a3 + R a6)."""
    rows = []
    for xf, th_deg, be_deg in layout:
        x, th, be = xf * length_mm, np.deg2rad(th_deg), np.deg2rad(be_deg)
        c, s = np.cos(be), np.sin(be)
        ax, sc = c * c - nu * s * s, s * c
        r = radius_mm
        rows.append(
            [
                ax,
                ax * r * np.sin(th) * x + sc * np.cos(th) * m_mm2,
                ax * r * np.cos(th) * x - sc * np.sin(th) * m_mm2,
                ax * r * np.sin(th),
                ax * r * np.cos(th),
                sc * r,
            ]
        )
    return np.array(rows)


def _condition(layout, leg):
    a = _strain_map(layout, leg.length_mm, leg.radius_mm, leg.poisson, leg.m_mm2)
    norms = np.linalg.norm(a, axis=0)
    if (norms == 0).any():  # a parameter no sensor sees: singular
        return np.inf
    return float(np.linalg.cond(a / norms))


def test_table1_layout_is_well_conditioned(model):
    leg = model.legs[0]
    rep = F.report(leg)
    independent = _condition(rep.layout, leg)
    assert rep.condition == pytest.approx(independent, rel=1e-9)
    assert round(rep.condition, 2) == TABLE1_CONDITION and not rep.singular
    assert rep.smallest_singular_value == pytest.approx(
        np.linalg.svd(
            (m := _strain_map(rep.layout, leg.length_mm, leg.radius_mm, leg.poisson, leg.m_mm2))
            / np.linalg.norm(m, axis=0),
            compute_uv=False,
        )[-1],
        rel=1e-9,
    )


def test_axial_only_layout_is_singular(model):
    # the paper's own counter-example: all beta = 0, torsion (a6) invisible
    leg = model.legs[0]
    axial = replace(leg, beta_deg=np.zeros(6), _ops={})
    rep = F.report(axial)
    assert rep.singular and not np.isfinite(rep.condition)
    a = _strain_map(rep.layout, leg.length_mm, leg.radius_mm, leg.poisson, leg.m_mm2)
    assert np.linalg.matrix_rank(a) == 5 and np.abs(a[:, 5]).max() == 0.0


def test_a_singular_layout_names_what_it_cannot_see(model):
    from antenna_metrology.fbg.placement import PARAMETER_NAMES, identifiability

    leg = model.legs[0]
    for x_frac, beta in ((None, 0.0), (0.2, 0.0)):
        x = leg.x_mm if x_frac is None else np.full(6, x_frac * leg.length_mm)
        lay = replace(leg, x_mm=x, beta_deg=np.full(6, beta), _ops={})
        rep = F.report(lay)
        # independent: the parameters with a component in the null space of the map above
        a = _strain_map(rep.layout, leg.length_mm, leg.radius_mm, leg.poisson, leg.m_mm2)
        a = a / np.where(np.linalg.norm(a, axis=0) > 0, np.linalg.norm(a, axis=0), 1)
        _, sv, vt = np.linalg.svd(a)
        rank = int((sv > 1e-10 * sv[0]).sum())
        want = tuple(PARAMETER_NAMES[k] for k in np.flatnonzero(np.abs(vt[rank:]).max(0) > 1e-6))
        none, unseen = identifiability(lay)
        assert none == () and unseen == want
        # axial only: the torsion; all at one station as well: the bending gradients
        # and the bending at the base cannot be told apart (a2 x + a4 at one x)
        assert unseen[-1] == "a6 (torsion)" and len(unseen) == (1 if x_frac is None else 5)
    assert identifiability(leg) == ((), ())


def test_proposed_layout_is_a_local_optimum_of_the_independent_map(model):
    leg = model.legs[0]
    stations, thetas, betas = (0.2, 0.8), tuple(range(-165, 181, 15)), (0.0, 30.0, 45.0, -45.0)
    best = F.propose(leg, stations=stations, thetas_deg=thetas, betas_deg=betas, rounds=50)
    cond = _condition(best.layout, leg)
    # what the search reports is the condition of the layout it returns
    assert best.condition == pytest.approx(cond, rel=1e-9)
    assert cond <= TABLE1_CONDITION
    # and no single-sensor move on the same grid improves it (brute force over
    # every sensor and every option, 6 x 2 x 24 x 4 = 1152 layouts)
    for i in range(len(best.layout)):
        for xf in stations:
            for th in thetas:
                for be in betas:
                    lay = list(best.layout)
                    lay[i] = (xf, float(th), be)
                    assert _condition(lay, leg) >= cond * (1 - 1e-9), (i, xf, th, be)


def test_default_search_finds_the_documented_layout(model):
    # docs/fbg.md: coordinate descent over stations, theta in 15 deg steps and
    # beta in {0, +-30, +-45, +-60} finds 3.96 from Table 1's 4.32
    best = F.propose(model.legs[0])
    assert round(best.condition, 2) == 3.96
    assert best.condition == pytest.approx(_condition(best.layout, model.legs[0]), rel=1e-9)


def test_placement_summary_json(model):
    s = F.placement(model)
    doc = json.loads(json.dumps(s.as_dict(), allow_nan=False))
    assert list(doc["legs"]) == list(model.leg_names)
    for name, entry in doc["legs"].items():
        leg = model.legs[model.leg_index(name)]
        assert entry["condition"] == pytest.approx(_condition(entry["layout"], leg), rel=1e-9)
        assert "proposed" not in entry and entry["singular"] is False


def test_redundancy_warnings(model):
    from antenna_metrology.twin.fbg_validation import seed_fbg

    # the Table 1 layout (six per leg): every leg says so; the bundled one: none
    lines = F.redundancy_warnings(model)
    assert len(lines) == 4 and all("cannot be detected" in x for x in lines)
    assert F.redundancy_warnings(F.PlatformModel.from_config(seed_fbg())) == []
