"""Defects of the new-user review (hexapod): bad input refused, edges consistent."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.errors import InputError, ShapeError
from antenna_metrology.hexapod import Hexapod, workspace


def _hx(name):
    return Hexapod.from_config(parse_config(tomllib.loads(example_text(name))).hexapod)


LAB = _hx("seed-hexapod-lab")
L0 = LAB.nominal_lengths


@pytest.mark.parametrize(
    "lengths",
    [
        [np.nan] * 6,  # review 1: was the nominal pose, converged, residual 0
        [np.inf] * 6,
        [1e308] * 6,  # review 2: was a NaN pose "converged"
        [0.0] * 6,  # review 3: zero and negative lengths ran 50 iterations
        -L0,
        [*L0[:5], np.nan],
    ],
)
def test_forward_and_solve_pose_refuse_impossible_lengths(lengths):
    with pytest.raises(InputError, match="finite, > 0"):
        LAB.forward(lengths)
    with pytest.raises(InputError, match="finite, > 0"):
        LAB.solve_pose(lengths)


def test_forward_refuses_a_nan_row_in_a_batch_and_a_nan_start():
    with pytest.raises(InputError, match=r"pose \(1,\) L6 = nan"):  # row 1, strut L6
        LAB.forward(np.stack([L0, [*L0[:5], np.nan]]))
    with pytest.raises(InputError, match="start: the pose must be finite"):
        LAB.forward(L0 + 1, start=[np.nan] * 6)
    # review 17: a start of the wrong shape is a ShapeError, not numpy's ValueError
    with pytest.raises(ShapeError, match="start"):
        LAB.forward(L0, start=np.zeros(5))
    with pytest.raises(InputError, match="expected numbers"):
        LAB.lengths(["a"] * 6)


def test_clean_forward_unchanged():
    # the validation does not change a clean solve: nominal lengths -> nominal pose
    res = LAB.forward(L0)
    assert bool(res.converged) and float(res.residual_mm) <= 1e-9
    np.testing.assert_allclose(res.subreflector2platform, LAB.subreflector2platform_nominal)


def test_nan_pose_is_never_commanded():
    # review 18: a NaN displacement was "out-of-range" with no violation and a NaN
    # "nearest reachable" pose
    with pytest.raises(InputError, match="pose must be finite"):
        LAB.command([np.nan, 0, 0, 0, 0, 0], relative=True)
    with pytest.raises(InputError, match="pose must be finite"):
        LAB.command([0, 0, np.inf, 0, 0, 0])


def test_nearest_reachable_refuses_an_unreachable_start():
    far = LAB.pose_from_displacement([0, 0, 0, 50.0, 0, 0])
    farther = LAB.pose_from_displacement([0, 0, 0, 60.0, 0, 0])
    with pytest.raises(InputError, match="pose_from is itself beyond a limit"):
        LAB.nearest_reachable(far, farther)
    with pytest.raises(InputError, match="pose_to"):
        LAB.nearest_reachable(LAB.subreflector2platform_nominal, [np.nan] * 6)


def test_workspace_validates_its_arguments():
    # review 19: max_mm=-1 gave x (1, -1); iterations=0 gave (0, 0)
    with pytest.raises(InputError, match="max_mm"):
        workspace(LAB, max_mm=-1)
    with pytest.raises(InputError, match="max_deg"):
        workspace(LAB, max_deg=np.nan)
    with pytest.raises(InputError, match="iterations"):
        workspace(LAB, iterations=0)


@pytest.mark.parametrize("name", ["seed-hexapod-lab", "telescope-110m"])
def test_workspace_ends_are_reachable_by_ik_and_fk(name):
    # review 13: on the telescope's hexapod the ry ends were commanded ok but the
    # pose FK found from their lengths exceeded the stroke by 2.3e-13 mm (rounding);
    # the ends are now moved inwards by 1e-9 of the bound
    hx = _hx(name)
    ws = workspace(hx)
    for k, field in enumerate(ws.ranges):
        for end in ws[field]:
            d = np.zeros(6)
            d[k] = end
            cmd = hx.command(d, relative=True)
            assert cmd.ok, (field, end)
            sol = hx.solve_pose(cmd.lengths_mm)
            assert sol.status == "ok", (field, end, sol.violations)
    # and still the bisection's end to within 2e-9 of the bound (1e-9 moved + 2^-50)
    full = workspace(hx, iterations=50)
    d = np.zeros(6)
    d[2] = full["z_mm"][1] + 2e-9 * 1000.0
    assert not hx.command(d, relative=True).ok


def test_strut_plot_legend_matches_the_visible_curves():
    # review 30: about z the struts move in two groups of three: 6 legend entries, 2 curves
    from antenna_metrology.report.hexapod import plot_strut_lengths

    rz = np.linspace(-10, 10, 21)
    ln = np.array([LAB.command([0, 0, 0, 0, 0, a], relative=True).requested_lengths_mm for a in rz])
    fig = plot_strut_lengths(ln, x=rz)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert len(labels) == len(fig.axes[0].lines) == 2
    # struts named as in --lengths (L1-L6), not by their 0-based index
    assert labels == ["struts L1, L3, L5", "struts L2, L4, L6"]
    fig = plot_strut_lengths(
        LAB.lengths(LAB.pose_from_displacement(np.outer(rz, [1, 2, 0, 0, 0, 0])))
    )
    assert len(fig.axes[0].lines) == 6


def test_nearest_reachable_is_the_exported_result_and_limits_use_config_names():
    # review 25: a bare tuple though NearestReachable is exported; review 26: excess keys
    # base_joint_deg / platform_joint_deg beside the config's *_max_deg
    from antenna_metrology.hexapod import LIMITS, NearestReachable

    pose = LAB.pose_from_displacement([0, 0, 40.0, 0, 0, 0])
    near = LAB.nearest_reachable(LAB.subreflector2platform_nominal, pose)
    assert isinstance(near, NearestReachable) and 0 < near.fraction < 1
    q, frac = near  # unpacks as before
    assert frac == near.fraction
    np.testing.assert_array_equal(q, near.subreflector2platform)
    np.testing.assert_array_equal(near.lengths_mm, LAB.lengths(q))
    assert LIMITS == tuple(LAB.check(pose).excess)
    assert {"base_joint_max_deg", "platform_joint_max_deg"} <= set(LIMITS)
    for name in LIMITS:
        assert hasattr(LAB, name)  # each key is the Hexapod / [hexapod.limits] field
