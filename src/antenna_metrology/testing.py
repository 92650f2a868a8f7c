"""Assertions for tests and notebooks that compare poses (docs/conventions.md).

``assert_pose_close`` compares poses ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)``
with separate tolerances for the translation (mm) and the rotation. The rotation
is compared as the angle of the relative rotation ``R_actual^T R_desired``, not
Euler angle by Euler angle, so poses near a gimbal singularity or across the
+-180 deg wrap compare correctly.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .errors import ShapeError
from .frames import POSE_FIELDS, rotation_angle_deg, rotation_from_euler_deg

__all__ = ["assert_pose_close"]


def assert_pose_close(
    actual: ArrayLike,
    desired: ArrayLike,
    *,
    atol_mm: float,
    atol_deg: float,
    err_msg: str = "",
) -> None:
    """Raise ``AssertionError`` unless every pose in ``actual`` is close to ``desired``.

    Parameters
    ----------
    actual, desired : array_like, shape (..., 6)
        Poses, broadcast against each other.
    atol_mm : float
        Largest allowed translation error, the Euclidean norm of the difference (mm).
    atol_deg : float
        Largest allowed rotation error, the angle of ``R_actual^T R_desired`` (deg).
    err_msg : str
        Prefixed to the failure message.

    Raises
    ------
    AssertionError
        With the worst pose's index, its translation and rotation errors, and both poses.
    ShapeError
        A trailing dimension other than 6.
    """
    a = np.asarray(actual, dtype=float)
    d = np.asarray(desired, dtype=float)
    for name, x in (("actual", a), ("desired", d)):
        if x.ndim == 0 or x.shape[-1] != 6:
            raise ShapeError(f"{name}: expected shape (..., 6), got {x.shape}")
    a, d = np.broadcast_arrays(a, d)
    dt = np.linalg.norm(a[..., :3] - d[..., :3], axis=-1)
    ra, rd = rotation_from_euler_deg(a[..., 3:]), rotation_from_euler_deg(d[..., 3:])
    dr = rotation_angle_deg(np.swapaxes(ra, -1, -2) @ rd)
    bad = ~((dt <= atol_mm) & (dr <= atol_deg))  # NaN counts as a failure
    if not bad.any():
        return
    # the worst pose: the largest excess over its tolerance (NaN first)
    excess = np.maximum(dt - atol_mm, dr - atol_deg)
    score = np.where(np.isnan(excess), np.inf, excess)
    idx = np.unravel_index(int(np.argmax(score)), score.shape)
    fmt = ", ".join
    raise AssertionError(
        f"{err_msg + ': ' if err_msg else ''}{int(bad.sum())} of {bad.size} poses differ; "
        f"worst at index {tuple(int(i) for i in idx)}: translation {dt[idx]:.3g} mm "
        f"(atol {atol_mm:g}), rotation {dr[idx]:.3g} deg (atol {atol_deg:g})\n"
        f"  actual:  {fmt(f'{k}={v:.9g}' for k, v in zip(POSE_FIELDS, a[idx], strict=True))}\n"
        f"  desired: {fmt(f'{k}={v:.9g}' for k, v in zip(POSE_FIELDS, d[idx], strict=True))}"
    )
