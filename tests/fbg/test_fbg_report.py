"""FBG plots (report/fbg.py): PNGs written, titled, a unit on every axis label."""

from __future__ import annotations

import re

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.errors import InputError, ShapeError

pytest.importorskip("matplotlib")
from antenna_metrology.report.fbg import (
    plot_leg_deflection,
    plot_platform,
    plot_solution,
    plot_strains,
)

UNIT = re.compile(r"\([^)]+\)|\[[^\]]+\]")


@pytest.fixture(scope="module")
def solved(structure, model):
    truth = F.solve_structure(structure, [0.0, 30.0, 60.0, 90.0])
    res = F.solve_platform(model, truth.strain, model.gravity_change(truth.pitch_deg))
    return truth, res


def _check(fig, path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig._suptitle is not None and fig._suptitle.get_text()
    axes = fig.get_axes()
    assert axes
    for ax in axes:
        assert ax.get_title()
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            assert UNIT.search(label), f"no unit in {label!r}"


def test_every_plot_is_written_with_units(tmp_path, model, solved):
    truth, res = solved
    pitch = dict(x=truth.pitch_deg, x_label="pitch (deg)")
    p = tmp_path / "strains.png"
    _check(plot_strains(model, res, path=p, **pitch), p)
    p = tmp_path / "deflection.png"
    _check(plot_leg_deflection(F.leg_deflection(model, res), path=p, **pitch), p)
    p = tmp_path / "platform.png"
    _check(plot_platform(res, truth=truth.platform_displacement, path=p, **pitch), p)
    p = tmp_path / "all.png"
    fig = plot_solution(model, res, path=p)  # against t_s by default
    _check(fig, p)
    assert len(fig.get_axes()) == 2 * len(model.legs) + 2
    assert fig.get_axes()[0].get_xlabel() == "time (s)"


def test_plot_strains_draws_every_sensor(model, solved):
    _, res = solved
    fig = plot_strains(model, res)
    for j, ax in enumerate(fig.get_axes()):
        cols = np.flatnonzero(model.sensor_leg == j)
        assert [line.get_label() for line in ax.get_lines()] == [
            model.sensor_names[i] for i in cols
        ]
        np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), res.strain[:, cols[0]] * 1e6)


def test_plot_arguments_are_checked(model, solved):
    _, res = solved
    with pytest.raises(ShapeError, match=r"\(4,\)"):
        plot_platform(res, x=[0.0, 1.0], x_label="pitch (deg)")
    with pytest.raises(InputError, match="x_label"):
        plot_platform(res, x=[0.0, 1.0, 2.0, 3.0])
    with pytest.raises(ShapeError, match="truth"):
        plot_platform(res, truth=np.zeros((2, 6)))
