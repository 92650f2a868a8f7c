"""Bad input to the PSD API: ShapeError for shapes, InputError for names and options."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.errors import InputError, ShapeError
from antenna_metrology.psd import (
    SpotFrames,
    crlb,
    fit_beams,
    simulate_spots,
    solve_poses,
    spots_to_frames,
)


@pytest.fixture(scope="module")
def columns(telescope):
    return simulate_spots(telescope, telescope.body_nominal[None], [0.0], noise_um=0)


def test_spots_table_problems(telescope, columns):
    with pytest.raises(InputError, match=r"missing column\(s\) \['v_mm'\]"):
        spots_to_frames(telescope, {k: v for k, v in columns.items() if k != "v_mm"})
    short = dict(columns, u_mm=columns["u_mm"][:-1])
    with pytest.raises(ShapeError, match="one length"):
        spots_to_frames(telescope, short)
    frames = SpotFrames.from_columns(telescope, columns)
    with pytest.raises(ShapeError, match="uv_mm"):
        SpotFrames(
            frames.frame, frames.t_s, frames.slot_det, frames.slot_beam,
            frames.uv_mm[:, :3], frames.bad, frames.message,
        )  # fmt: skip
    with pytest.raises(ShapeError, match="1-D"):
        frames[np.zeros((1, 1), dtype=int)]


def test_solver_arguments(telescope, columns):
    frames = SpotFrames.from_columns(telescope, columns)
    with pytest.raises(InputError, match="SpotFrames alone"):
        solve_poses(telescope, frames, frames.slot_beam, frames.uv_mm)
    with pytest.raises(InputError, match="needs slot_det, slot_beam and uv_mm"):
        solve_poses(telescope, frames.slot_det)
    with pytest.raises(ShapeError, match="start"):
        solve_poses(telescope, frames, start=np.zeros(5))
    with pytest.raises(ShapeError, match="prior_mean"):
        solve_poses(telescope, frames, prior_mean=np.zeros(3), prior_sigma=np.ones(3))
    with pytest.raises(InputError, match="detector index out of range"):
        solve_poses(telescope, [9], [0], np.zeros((1, 1, 2)))
    with pytest.raises(InputError, match="init"):
        solve_poses(telescope, frames, init="guess")


def test_model_and_bound_shapes(telescope):
    with pytest.raises(ShapeError, match="simulate"):
        simulate_spots(telescope, np.zeros((2, 5)), [0.0, 1.0])
    with pytest.raises(ShapeError, match=r"\(\.\.\., 6\)"):
        crlb(telescope, np.zeros(4))
    with pytest.raises(InputError, match="beam index out of range"):
        crlb(telescope, telescope.body_nominal, slots=([0], [99]))
    with pytest.raises(InputError, match="beam index out of range"):
        telescope.predict(telescope.body_nominal, [0], [99])
    with pytest.raises(ShapeError, match="points"):
        fit_beams(["a", "a"], np.zeros((3, 3)))
