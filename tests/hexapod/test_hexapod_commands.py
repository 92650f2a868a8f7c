"""Checked commands (IK with limits, FK with status, Eq. A1-A2 compensation), typed results."""

from __future__ import annotations

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology import hexapod
from antenna_metrology.errors import InputError, ShapeError
from antenna_metrology.frames import compose, pose_to_dict
from antenna_metrology.hexapod import (
    Hexapod,
    PoseSolution,
    StrutCommand,
    compensate,
    compensate_measured,
    compensation_command,
)
from antenna_metrology.testing import assert_pose_close

LAB = Hexapod.from_config(am.load_example("seed-hexapod-lab").hexapod)


def test_command_within_limits():
    delta = np.array([1.0, -2.0, 3.0, 0.5, 0.2, 0.1])
    cmd = LAB.command(delta, relative=True)
    assert isinstance(cmd, StrutCommand) and cmd.ok and cmd.nearest_reachable is None
    pose = LAB.pose_from_displacement(delta)
    np.testing.assert_array_equal(cmd.subreflector2platform, pose)
    np.testing.assert_array_equal(cmd.lengths_mm, LAB.lengths(pose))
    np.testing.assert_allclose(cmd.delta_lengths_mm, LAB.lengths(pose) - LAB.nominal_lengths)
    doc = cmd.as_dict()
    assert set(doc) == {
        "pose",  # review 24: the commanded pose, as PoseSolution.as_dict gives it
        "lengths_mm",
        "delta_lengths_mm",
        "status",
        "violations",
        "condition",
        "near_singular",
    }
    assert doc["lengths_mm"] == LAB.lengths(pose).tolist() and doc["violations"] == []
    assert list(doc["pose"].values()) == pose.tolist() and "rz_deg" in doc["pose"]
    assert doc["condition"] == pytest.approx(float(LAB.condition(pose)))


def test_command_beyond_limits_is_refused_with_the_nearest_pose():
    cmd = LAB.command([0, 0, 40.0, 0, 0, 0], relative=True)
    assert cmd.status == "out-of-range" and cmd.lengths_mm is None and not cmd.ok
    # every strut is 40 mm-ish longer: stroke and strut_max exceeded on all six
    assert sorted({(v.limit, v.strut) for v in cmd.violations}) == sorted(
        {(k, i) for k in ("strut_max_mm", "stroke_mm") for i in range(6)}
    )
    stroke = [v.excess for v in cmd.violations if v.limit == "stroke_mm"]
    np.testing.assert_allclose(
        stroke, np.abs(cmd.requested_lengths_mm - LAB.nominal_lengths) - LAB.stroke_mm
    )
    near = cmd.nearest_reachable
    assert 0 < near.fraction < 1 and LAB.check(near.subreflector2platform).ok
    # the stroke binds first: the nearest pose's longest strut change is the stroke
    assert np.abs(near.lengths_mm - LAB.nominal_lengths).max() == pytest.approx(
        LAB.stroke_mm, abs=1e-6
    )
    doc = cmd.as_dict()
    assert doc["lengths_mm"] is None
    assert doc["requested_lengths_mm"] == cmd.requested_lengths_mm.tolist()
    assert doc["nearest_reachable"]["pose"] == pose_to_dict(near.subreflector2platform)
    assert doc["nearest_reachable"]["fraction"] == near.fraction


def test_solve_pose_round_trip_and_statuses():
    pose = LAB.pose_from_displacement([2.0, 1.0, -3.0, 1.0, -0.5, 2.0])
    sol = LAB.solve_pose(LAB.lengths(pose))
    assert isinstance(sol, PoseSolution) and sol.status == "ok" and sol.iterations <= 12
    assert_pose_close(sol.subreflector2platform, pose, atol_mm=1e-9, atol_deg=1e-9)
    assert sol.as_dict()["pose"] == pose_to_dict(sol.subreflector2platform)
    # reachable lengths of a pose beyond a limit: solved, then flagged
    far = LAB.pose_from_displacement([0, 0, 0, 0, 0, 40.0])
    bad = LAB.solve_pose(LAB.lengths(far))
    assert bad.status == "out-of-range" and bad.violations
    with pytest.raises(ShapeError, match=r"expected shape \(6,\)"):
        LAB.solve_pose([1.0, 2.0])
    with pytest.raises(ShapeError, match=r"expected shape \(6,\)"):
        LAB.command(np.zeros((2, 6)))


def test_compensate_is_eq_a1_a2_checked():
    f2a0 = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 0.0])
    moved = np.array([0.3, -0.2, -0.5, 0.01, -0.02, 0.005])
    cmd = compensate(LAB, f2a0, moved)
    expect = compensation_command(LAB, f2a0, moved)
    np.testing.assert_array_equal(cmd.subreflector2platform, expect)
    assert cmd.ok
    # Eq. A2: the strut changes restore the subreflector's antenna-frame pose
    s2a = compose(compose(moved, f2a0), cmd.subreflector2platform)
    assert_pose_close(
        s2a, compose(f2a0, LAB.subreflector2platform_nominal), atol_mm=1e-9, atol_deg=1e-9
    )
    measured = compose(compose(moved, f2a0), LAB.subreflector2platform_nominal)
    again = compensate_measured(LAB, f2a0, measured, LAB.subreflector2platform_nominal)
    assert_pose_close(again.subreflector2platform, expect, atol_mm=1e-9, atol_deg=1e-9)
    with pytest.raises(ShapeError, match="platform2antenna_nominal"):
        compensation_command(LAB, np.zeros(5), moved)


def test_violations_index_errors():
    chk = LAB.check(np.stack([LAB.subreflector2platform_nominal] * 2))
    assert chk.violations(1) == []
    with pytest.raises(InputError, match="outside the batch"):
        chk.violations(5)


def test_hexapod_validates_its_arrays():
    with pytest.raises(ShapeError, match="base_joints_mm"):
        Hexapod(
            np.zeros((5, 3)),
            LAB.platform_joints_mm,
            LAB.pivot_mm,
            LAB.subreflector2platform_nominal,
            1.0,
            2.0,
            None,
            30.0,
            30.0,
        )


def test_public_api_names():
    assert {
        "Hexapod",
        "FKResult",
        "LimitCheck",
        "compensation_command",
        "command_from_measured_subreflector",
        "workspace",
    } <= set(hexapod.__all__)
    for name in hexapod.__all__:
        assert getattr(hexapod, name) is not None
