"""PSD figures (report/psd.py): written, titled, a unit on every axis label."""

from __future__ import annotations

import re

import numpy as np
import pytest

from antenna_metrology.errors import ShapeError
from antenna_metrology.frames import compose
from antenna_metrology.psd import SpotFrames, simulate_spots, solve_poses

pytest.importorskip("matplotlib")
from antenna_metrology.report.psd import plot_pose_errors, plot_spots

UNIT = re.compile(r"[(\[][^)\]]+[)\]]")


def _labels_have_units(fig):
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert axes
    for ax in axes:
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            if label:  # shared x axes label only the bottom row
                assert UNIT.search(label), label
        assert ax.get_ylabel(), "every panel has a y label"
    assert fig._suptitle is not None and fig._suptitle.get_text()


@pytest.fixture(scope="module")
def run(telescope):
    rng = np.random.default_rng(7)
    n = 40
    delta = np.column_stack([rng.normal(0, 0.2, (n, 3)), rng.normal(0, 0.005, (n, 3))])
    truth = compose(telescope.body_nominal, delta)
    frames = SpotFrames.from_columns(
        telescope, simulate_spots(telescope, truth, np.arange(n) * 0.1, seed=2)
    )
    return truth, frames, solve_poses(telescope, frames, init="start")


@pytest.mark.parametrize("with_truth", [True, False])
def test_pose_plot(run, tmp_path, with_truth):
    truth, _, res = run
    path = tmp_path / "pose.png"
    fig = plot_pose_errors(res, truth if with_truth else None, path=path)
    assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b"\x89PNG"
    assert len(fig.axes) == 6
    _labels_have_units(fig)
    labels = [ax.get_ylabel() for ax in fig.axes]
    # one unit per panel by its magnitude (units.py): the errors are sub-mm and
    # sub-0.1 deg (µm, arcsec); the pose itself is z ~ 6000 mm, the others small
    # (rx, rz ~ 0.005 deg -> arcsec, x ~ 0.2 mm -> µm)
    if with_truth:
        assert labels[0] == "x error (µm)" and labels[5] == "rz error (arcsec)"
    else:
        assert labels[0] == "x (µm)" and labels[4] == "z (mm)" and labels[5] == "rz (arcsec)"
    # the plotted values are the errors or the poses, in the label's unit
    ax_x, ax_rz = fig.axes[0], fig.axes[5]
    y = ax_x.lines[-1].get_ydata()
    want = res.body2antenna[:, 0] - truth[:, 0] if with_truth else res.body2antenna[:, 0]
    np.testing.assert_allclose(y, want * 1e3)  # mm -> µm
    y = ax_rz.lines[-1].get_ydata()
    want = res.body2antenna[:, 5] - truth[:, 5] if with_truth else res.body2antenna[:, 5]
    np.testing.assert_allclose(y, want * 3600)  # deg -> arcsec


def test_spots_plot(telescope, run, tmp_path):
    truth, frames, res = run
    path = tmp_path / "spots.png"
    fig = plot_spots(telescope, frames, res.body2antenna, path=path)
    assert path.read_bytes()[:4] == b"\x89PNG"
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == list(telescope.detector_names)
    _labels_have_units(fig)
    # outline, measured, predicted on each detector; the outline is the active area
    outline = visible[0].lines[0]
    np.testing.assert_allclose(np.abs(outline.get_xdata()), telescope.half_size_mm[0, 0])
    assert len(visible[0].lines) == 3
    with pytest.raises(ShapeError):
        plot_spots(telescope, frames, truth[:3])
    with pytest.raises(ShapeError):
        plot_pose_errors(res, truth[:3])
