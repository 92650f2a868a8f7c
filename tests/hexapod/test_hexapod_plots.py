"""Hexapod figures: callable from the API on the typed results, titled, units on every axis."""

from __future__ import annotations

import re

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.errors import ShapeError
from antenna_metrology.hexapod import Hexapod, workspace

pytest.importorskip("matplotlib")
from antenna_metrology.report.hexapod import plot_strut_lengths, plot_workspace

UNIT = re.compile(r"\([^)]*\)|\[[^\]]*\]")
LAB = Hexapod.from_config(am.load_example("seed-hexapod-lab").hexapod)


def _check(fig, path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for ax in fig.get_axes():
        assert ax.get_title()
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            assert UNIT.search(label), f"axis label without a unit: {label!r}"


def test_workspace_figure(tmp_path):
    ws = workspace(LAB)
    fig = plot_workspace(ws, LAB, path=tmp_path / "w.png", n=21)
    _check(fig, tmp_path / "w.png")
    # one kind of quantity per axis: translations (mm), rotations (deg), the x-y region
    axes = fig.get_axes()
    assert len(axes) == 3
    assert axes[0].get_xlabel() == "reachable translation (mm)"  # lab ranges are ~20-45 mm
    assert axes[1].get_xlabel() == "reachable rotation (deg)"  # ~13-23 deg
    assert [t.get_text() for t in axes[0].get_yticklabels()] == ["x", "y", "z"]
    assert [t.get_text() for t in axes[1].get_yticklabels()] == ["rx", "ry", "rz"]
    # the bars are the ranges in the axis' unit
    bars = axes[1].patches
    lo, hi = ws.ranges["rz_deg"]
    assert bars[2].get_x() == pytest.approx(lo) and bars[2].get_width() == pytest.approx(hi - lo)
    assert len(plot_workspace(ws).get_axes()) == 2  # the ranges alone


def test_strut_lengths_figure(tmp_path):
    d = np.zeros((11, 6))
    d[:, 2] = np.linspace(-10, 10, 11)
    fig = plot_strut_lengths(
        LAB.lengths(LAB.pose_from_displacement(d)),
        LAB,
        x=d[:, 2],
        xlabel="z displacement (mm)",
        path=tmp_path / "s.png",
    )
    _check(fig, tmp_path / "s.png")
    with pytest.raises(ShapeError, match=r"\(n, 6\)"):
        plot_strut_lengths(np.zeros((3, 5)))
