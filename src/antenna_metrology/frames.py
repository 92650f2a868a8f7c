"""Frames, poses and point-set transforms: the one conventions module.

Every chain uses these functions; ``docs/conventions.md`` states the same rules in
prose. In short:

* A **pose** is the 6-vector ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)`` of a
  *child* frame in a *parent* frame, meaning ``p_parent = t + R @ p_child`` with
  ``t = (x, y, z)`` and ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``: active, right-handed
  rotations, identical to ``scipy.spatial.transform.Rotation.from_euler("xyz",
  (rx, ry, rz), degrees=True)`` (lower-case "xyz" is scipy's extrinsic sequence).
* A pose is named ``child2parent`` (``psd2body``, ``body2antenna``), as in
  pytransform3d. ``compose(b2c, a2b)`` is ``a2c``: the same order as the matrix
  product ``T_b2c @ T_a2b``.
* Internally lengths are mm and angles radians; angles cross the public boundary
  in degrees only inside a pose vector or in names ending ``_deg``.
* Every function accepts leading batch dimensions: a pose is ``(..., 6)``, a
  rotation ``(..., 3, 3)``, a point set ``(..., N, 3)``; the batch shapes
  broadcast.

The seven-parameter Bursa/Helmert small-angle transform exists in two sign
conventions (EPSG Guidance Note 7-2, methods 1033 and 1032):

* ``"position_vector"``: ``M(e) = I + [e]x``, the first-order form of the active
  rotation used by poses here;
* ``"coordinate_frame"``: ``M(e) = I - [e]x``, its transpose. The PSD paper's
  Eq. 13 (Lin et al. 2022) is this one; ``tests/test_frames.py`` shows it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _compiled
from .errors import InputError, ShapeError

__all__ = [
    "HELMERT_CONVENTIONS",
    "POSE_FIELDS",
    "HelmertFit",
    "SimilarityFit",
    "compose",
    "euler_deg_from_rotation",
    "helmert_fit",
    "helmert_matrix",
    "helmert_transform",
    "invert",
    "matrix_from_pose",
    "pose_difference",
    "pose_from_dict",
    "pose_from_matrix",
    "pose_from_rt",
    "pose_to_dict",
    "rotation_angle_deg",
    "rotation_from_euler_deg",
    "rt_from_pose",
    "skew",
    "so3_exp",
    "so3_log",
    "transform_points",
    "umeyama",
]

#: Names of the six pose components, in order, with their units.
POSE_FIELDS: tuple[str, ...] = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")

HelmertConvention = Literal["position_vector", "coordinate_frame"]
HELMERT_CONVENTIONS: tuple[str, ...] = ("position_vector", "coordinate_frame")

FloatArray = NDArray[np.float64]


def _trailing(x: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    """Return ``x`` as a float array whose trailing dimensions are ``shape``."""
    a = np.asarray(x, dtype=np.float64)
    n = len(shape)
    if a.ndim < n or a.shape[a.ndim - n :] != shape:
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {a.shape}")
    return a


def _points(x: ArrayLike, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < 2 or a.shape[-1] != 3:
        raise ShapeError(f"{name}: expected shape (..., N, 3), got {a.shape}")
    return a


def _point_pairs(src_mm: ArrayLike, dst_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Corresponding point sets ``(..., N, 3)``, broadcast against each other."""
    src = _points(src_mm, "src_mm")
    dst = _points(dst_mm, "dst_mm")
    if src.shape[-2] != dst.shape[-2]:
        raise ShapeError(
            f"src_mm and dst_mm must hold the same number of points, got "
            f"{src.shape[-2]} and {dst.shape[-2]}"
        )
    src, dst = np.broadcast_arrays(src, dst)
    return src, dst


# --------------------------------------------------------------------------- rotations


def skew(v: ArrayLike) -> FloatArray:
    """Cross-product matrix ``[v]x`` with ``[v]x @ w == cross(v, w)``.

    Parameters
    ----------
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    v = _trailing(v, (3,), "v")
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotation_from_euler_deg(r_deg: ArrayLike) -> FloatArray:
    """Rotation matrix ``Rz(rz) @ Ry(ry) @ Rx(rx)`` from ``(rx, ry, rz)`` in degrees.

    Parameters
    ----------
    r_deg : array_like, shape (..., 3)
        ``(rx_deg, ry_deg, rz_deg)``.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Active rotation; equals scipy ``Rotation.from_euler("xyz", r_deg,
        degrees=True).as_matrix()``.
    """
    r = np.deg2rad(_trailing(r_deg, (3,), "r_deg"))
    # one cos and one sin over all three angles (the same values as one call per
    # angle): the call overhead, not the arithmetic, is the cost of small batches
    c, s = np.cos(r), np.sin(r)
    cx, cy, cz = c[..., 0], c[..., 1], c[..., 2]
    sx, sy, sz = s[..., 0], s[..., 1], s[..., 2]
    out = np.empty((*r.shape[:-1], 3, 3))
    out[..., 0, 0] = cz * cy
    out[..., 0, 1] = cz * sy * sx - sz * cx
    out[..., 0, 2] = cz * sy * cx + sz * sx
    out[..., 1, 0] = sz * cy
    out[..., 1, 1] = sz * sy * sx + cz * cx
    out[..., 1, 2] = sz * sy * cx - cz * sx
    out[..., 2, 0] = -sy
    out[..., 2, 1] = cy * sx
    out[..., 2, 2] = cy * cx
    return out


def euler_deg_from_rotation(rotation: ArrayLike) -> FloatArray:
    """Inverse of :func:`rotation_from_euler_deg`: ``(rx, ry, rz)`` in degrees.

    ``ry`` is returned in [-90, 90] deg, ``rx`` and ``rz`` in (-180, 180]. At
    ``ry = +-90 deg`` (gimbal lock, far from any subreflector or leg pose) ``rx``
    and ``rz`` are not separable and ``rz`` is set to 0.

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    m = _trailing(rotation, (3, 3), "rotation")
    cy = np.hypot(m[..., 0, 0], m[..., 1, 0])
    ry = np.arctan2(-m[..., 2, 0], cy)
    rx = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    rz = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    locked = cy < 1e-12
    if np.any(locked):
        # R = Rz Ry(+-90) Rx depends on rz -+ rx only; put it all in rx.
        rx = np.where(locked, np.arctan2(-m[..., 1, 2], m[..., 1, 1]), rx)
        rz = np.where(locked, 0.0, rz)
    return np.rad2deg(np.stack([rx, ry, rz], axis=-1))


def so3_exp(omega_rad: ArrayLike) -> FloatArray:
    """Rotation matrix of a rotation vector (Rodrigues' formula).

    Parameters
    ----------
    omega_rad : array_like, shape (..., 3)
        Rotation vectors: axis times angle (rad).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``exp([omega]x)``; a series expansion below 1e-8 rad keeps full precision.
    """
    w = _trailing(omega_rad, (3,), "omega_rad")
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    k = skew(w)
    small = th < 1e-8
    th_s = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(th_s) / th_s)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(th_s)) / th_s**2)
    return np.eye(3) + a * k + b * (k @ k)


def so3_log(rotation: ArrayLike) -> FloatArray:
    """Rotation vector of rotation matrices, the inverse of :func:`so3_exp`.

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)
        Proper rotation matrices.

    Returns
    -------
    ndarray, shape (..., 3)
        Axis times angle (rad), for angles below 180 deg (at 180 deg the axis is ambiguous).
    """
    r = _trailing(rotation, (3, 3), "rotation")
    v = 0.5 * np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]],
        axis=-1,
    )
    s = np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(r, axis1=-2, axis2=-1) - 1.0)
    ang = np.arctan2(s, c)
    fac = np.where(s > 1e-15, ang / np.where(s > 1e-15, s, 1.0), 1.0)
    return v * fac[..., None]


def rotation_angle_deg(rotation: ArrayLike) -> FloatArray:
    """Angle of a rotation matrix in degrees, in [0, 180].

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (...)
    """
    m = _trailing(rotation, (3, 3), "rotation")
    # arctan2 of (|axis * sin|, cos) keeps full precision at small angles,
    # where arccos((trace - 1) / 2) loses half the digits.
    s = 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )
    c = 0.5 * (np.trace(m, axis1=-2, axis2=-1) - 1.0)
    return np.rad2deg(np.arctan2(np.linalg.norm(s, axis=-1), c))


# --------------------------------------------------------------------------- poses


def rt_from_pose(pose: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Split a pose into its rotation matrix and translation.

    Parameters
    ----------
    pose : array_like, shape (..., 6)
        ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)`` of child in parent.

    Returns
    -------
    rotation : ndarray, shape (..., 3, 3)
    translation_mm : ndarray, shape (..., 3)
    """
    p = _trailing(pose, (6,), "pose")
    return rotation_from_euler_deg(p[..., 3:]), p[..., :3].copy()


def pose_from_rt(rotation: ArrayLike, translation_mm: ArrayLike) -> FloatArray:
    """Pose vector from a rotation matrix and a translation.

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)
        Proper rotation ``R`` of the child frame in the parent (``p_parent = t + R p_child``).
    translation_mm : array_like, shape (..., 3)
        Translation ``t`` (mm); broadcast against ``rotation``.

    Returns
    -------
    ndarray, shape (..., 6)
        ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)`` (docs/conventions.md).
    """
    r = _trailing(rotation, (3, 3), "rotation")
    t = _trailing(translation_mm, (3,), "translation_mm")
    e = euler_deg_from_rotation(r)
    t, e = np.broadcast_arrays(t, e)
    return np.concatenate([t, e], axis=-1)


def matrix_from_pose(pose: ArrayLike) -> FloatArray:
    """Homogeneous 4x4 matrix ``T`` with ``p_parent = T @ [p_child, 1]``.

    Parameters
    ----------
    pose : array_like, shape (..., 6)

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    r, t = rt_from_pose(pose)
    out = np.zeros((*t.shape[:-1], 4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def pose_from_matrix(matrix: ArrayLike) -> FloatArray:
    """Pose vector from a homogeneous transform, the inverse of :func:`matrix_from_pose`.

    Parameters
    ----------
    matrix : array_like, shape (..., 4, 4)
        Homogeneous transforms with a proper rotation block; translation in mm.

    Returns
    -------
    ndarray, shape (..., 6)
        ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)``.
    """
    m = _trailing(matrix, (4, 4), "matrix")
    return pose_from_rt(m[..., :3, :3], m[..., :3, 3])


def _pose_rows(x: ArrayLike) -> FloatArray | None:
    """``x`` as poses (n, 6), float64 and C-ordered, for the compiled kernels; None
    when it is not one or two dimensions of poses (the numpy path then)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim not in (1, 2) or a.shape[-1] != 6:
        return None
    return np.ascontiguousarray(a.reshape(-1, 6))


def _compiled_compose(b2c: ArrayLike, a2b: ArrayLike) -> FloatArray | None:
    """:func:`compose` by the compiled kernel, for one or two dimensions of poses whose
    rows broadcast; None otherwise. The same values as numpy's to an ulp (the sums in
    another order; at the +-180 deg cut either side): used once numba is loaded
    (``_compiled.loaded()``), as by the monitor, where the numpy path's ~35 us of call
    overhead per compose of a few rows was a tenth of a replay's batch thread."""
    b, a = _pose_rows(b2c), _pose_rows(a2b)
    if b is None or a is None:
        return None
    nb, na = len(b), len(a)
    if nb != na and nb != 1 and na != 1:
        return None  # numpy's path raises its broadcast error
    n = 0 if min(nb, na) == 0 else max(nb, na)
    out = np.empty((n, 6))
    _compiled.compose_rows(b, a, out)
    return out if max(np.ndim(b2c), np.ndim(a2b)) == 2 else out[0]


def compose(b2c: ArrayLike, a2b: ArrayLike) -> FloatArray:
    """Chain two poses: ``a2c = b2c o a2b`` (matrix order ``T_b2c @ T_a2b``).

    Parameters
    ----------
    b2c, a2b : array_like, shape (..., 6)
        Broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 6)
        Pose of frame a in frame c.

    Notes
    -----
    Once numba is loaded in the process (the ``fast`` extra; the monitor loads it),
    one- and two-dimensional input goes through a compiled kernel: the same values
    to an ulp, 15-30x less time for a few rows; an angle at +-180 deg may land on the
    other side of the cut than numpy's path puts it (the same rotation: compare
    angles modulo 360).
    """
    if _compiled.loaded():
        out = _compiled_compose(b2c, a2b)
        if out is not None:
            return out
    r_bc, t_bc = rt_from_pose(b2c)
    r_ab, t_ab = rt_from_pose(a2b)
    r = r_bc @ r_ab
    t = t_bc + np.einsum("...ij,...j->...i", r_bc, t_ab)
    return pose_from_rt(r, t)


def invert(a2b: ArrayLike) -> FloatArray:
    """Inverse pose: ``b2a`` from ``a2b``.

    Parameters
    ----------
    a2b : array_like, shape (..., 6)

    Returns
    -------
    ndarray, shape (..., 6)
    """
    if _compiled.loaded():  # as compose's fast path
        rows = _pose_rows(a2b)
        if rows is not None:
            out = np.empty(rows.shape)
            _compiled.invert_rows(rows, out)
            return out if np.ndim(a2b) == 2 else out[0]
    r, t = rt_from_pose(a2b)
    rt = np.swapaxes(r, -1, -2)
    return pose_from_rt(rt, -np.einsum("...ij,...j->...i", rt, t))


def pose_difference(a2w: ArrayLike, b2w: ArrayLike) -> FloatArray:
    """Pose of frame b seen from frame a: ``b2a = invert(a2w) o b2w``.

    With ``a2w`` a nominal pose and ``b2w`` a measured one, this is the
    displacement in the nominal body's own axes; ``compose(a2w, result)`` gives
    ``b2w`` back.

    Parameters
    ----------
    a2w, b2w : array_like, shape (..., 6)

    Returns
    -------
    ndarray, shape (..., 6)
    """
    return compose(invert(a2w), b2w)


def transform_points(child2parent: ArrayLike, points_child_mm: ArrayLike) -> FloatArray:
    """Map points from the child frame to the parent frame.

    Parameters
    ----------
    child2parent : array_like, shape (..., 6)
    points_child_mm : array_like, shape (..., N, 3)

    Returns
    -------
    ndarray, shape (..., N, 3)
    """
    r, t = rt_from_pose(child2parent)
    p = _points(points_child_mm, "points_child_mm")
    return np.einsum("...ij,...nj->...ni", r, p) + t[..., None, :]


def pose_to_dict(pose: ArrayLike) -> dict[str, float]:
    """One pose as a dictionary keyed by the pose fields (for JSON output).

    Parameters
    ----------
    pose : array_like, shape (6,)
        ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)``.

    Returns
    -------
    dict of str to float
        ``{"x_mm": .., "y_mm": .., "z_mm": .., "rx_deg": .., "ry_deg": .., "rz_deg": ..}``.
    """
    p = _trailing(pose, (6,), "pose")
    if p.ndim != 1:
        raise ShapeError(f"pose: expected shape (6,), got {p.shape}")
    return {k: float(v) for k, v in zip(POSE_FIELDS, p, strict=True)}


def pose_from_dict(d: dict[str, float]) -> FloatArray:
    """Inverse of :func:`pose_to_dict`; a missing key is an error, not a zero.

    Parameters
    ----------
    d : dict of str to float
        Exactly the keys ``x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg``.

    Returns
    -------
    ndarray, shape (6,)

    Raises
    ------
    InputError
        A key is missing or unknown (the message lists the expected keys).
    """
    missing = [k for k in POSE_FIELDS if k not in d]
    if missing:
        raise InputError(f"pose: missing key(s) {missing}; expected {list(POSE_FIELDS)}")
    extra = sorted(set(d) - set(POSE_FIELDS))
    if extra:
        raise InputError(f"pose: unknown key(s) {extra}; expected {list(POSE_FIELDS)}")
    return np.array([float(d[k]) for k in POSE_FIELDS])


# --------------------------------------------------------------------------- Umeyama


@dataclass(frozen=True)
class SimilarityFit:
    """Result of :func:`umeyama`: ``dst ~= scale * rotation @ src + translation_mm``.

    Attributes
    ----------
    rotation : ndarray, shape (..., 3, 3)
    translation_mm : ndarray, shape (..., 3)
    scale : ndarray, shape (...)
        1 exactly when fitted without scale.
    rms_mm : ndarray, shape (...)
        Root-mean-square 3D residual over the points.
    well_posed : ndarray of bool, shape (...)
        False where the source points are collinear or coincident, so that the
        rotation about their line is not determined.
    """

    rotation: FloatArray
    translation_mm: FloatArray
    scale: FloatArray
    rms_mm: FloatArray
    well_posed: NDArray[np.bool_]

    @property
    def pose(self) -> FloatArray:
        """The rigid part as a pose vector ``(..., 6)`` (scale not included)."""
        return pose_from_rt(self.rotation, self.translation_mm)


def umeyama(
    src_mm: ArrayLike,
    dst_mm: ArrayLike,
    *,
    with_scale: bool = False,
    weights: ArrayLike | None = None,
) -> SimilarityFit:
    """Least-squares similarity (or rigid) transform between point sets.

    Umeyama (1991), "Least-squares estimation of transformation parameters
    between two point patterns", IEEE TPAMI 13(4), Eqs. 34-43: the closed form
    that minimises ``sum_i w_i |dst_i - (s R src_i + t)|^2`` over proper rotations
    (det R = +1, reflections excluded). Exact (to round-off) for noise-free data.

    Parameters
    ----------
    src_mm, dst_mm : array_like, shape (..., N, 3)
        Corresponding points, N >= 3 for a determined rotation.
    with_scale : bool
        Fit the scale ``s``; else ``s = 1`` (rigid fit).
    weights : array_like, shape (..., N), optional
        Non-negative point weights (default equal).

    Returns
    -------
    SimilarityFit
    """
    src, dst = _point_pairs(src_mm, dst_mm)
    n = src.shape[-2]
    if n < 1:
        raise ShapeError("umeyama: need at least one point pair")
    if weights is None:
        w = np.full(src.shape[:-1], 1.0 / n)
    else:
        w = np.broadcast_to(np.asarray(weights, dtype=np.float64), src.shape[:-1])
        if np.any(~np.isfinite(w)) or np.any(w < 0) or np.any(w.sum(-1) <= 0):
            raise InputError("umeyama: weights must be finite, >= 0 and not all zero")
        w = w / w.sum(-1, keepdims=True)
    mu_s = np.einsum("...n,...ni->...i", w, src)
    mu_d = np.einsum("...n,...ni->...i", w, dst)
    xs = src - mu_s[..., None, :]
    xd = dst - mu_d[..., None, :]
    cov = np.einsum("...n,...ni,...nj->...ij", w, xd, xs)  # Umeyama Eq. 38
    u, d, vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    sign = np.where(sign == 0, 1.0, sign)
    s_diag = np.ones((*sign.shape, 3))
    s_diag[..., 2] = sign  # Eq. 39-40: exclude reflections
    rot = np.einsum("...ij,...j,...jk->...ik", u, s_diag, vt)
    var_s = np.einsum("...n,...ni,...ni->...", w, xs, xs)
    if with_scale:
        scale = np.where(var_s > 0, np.sum(d * s_diag, axis=-1) / np.where(var_s > 0, var_s, 1), 1)
    else:
        scale = np.ones(sign.shape)
    t = mu_d - scale[..., None] * np.einsum("...ij,...j->...i", rot, mu_s)
    pred = scale[..., None, None] * np.einsum("...ij,...nj->...ni", rot, src) + t[..., None, :]
    rms = np.sqrt(np.mean(np.sum((dst - pred) ** 2, axis=-1), axis=-1))
    # Spread of the source points: the second singular value of their scatter
    # is zero when they are collinear; compare with the first, relative to
    # round-off of the coordinates.
    sv = np.linalg.svd(np.einsum("...n,...ni,...nj->...ij", w, xs, xs), compute_uv=False)
    well = sv[..., 1] > 1e-12 * np.maximum(sv[..., 0], 1e-300)
    well &= sv[..., 0] > 0
    return SimilarityFit(rot, t, scale, rms, well)


# --------------------------------------------------------------------------- Helmert


def helmert_matrix(eps_rad: ArrayLike, convention: HelmertConvention) -> FloatArray:
    """Small-angle rotation matrix of the seven-parameter transform.

    Parameters
    ----------
    eps_rad : array_like, shape (..., 3)
        ``(ex, ey, ez)`` in radians.
    convention : {"position_vector", "coordinate_frame"}
        ``"position_vector"``: ``I + [e]x`` (EPSG 1033), the linearised active
        rotation. ``"coordinate_frame"``: ``I - [e]x`` (EPSG 1032), which is the
        matrix of Lin et al. 2022, Eq. 13.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    e = _trailing(eps_rad, (3,), "eps_rad")
    sign = _convention_sign(convention)
    return np.eye(3) + sign * skew(e)


def _convention_sign(convention: str) -> float:
    if convention == "position_vector":
        return 1.0
    if convention == "coordinate_frame":
        return -1.0
    raise InputError(
        f"Helmert convention: expected one of {list(HELMERT_CONVENTIONS)}, got {convention!r}"
    )


def helmert_transform(
    params: ArrayLike, points_mm: ArrayLike, convention: HelmertConvention
) -> FloatArray:
    """Apply the seven-parameter transform ``P_T = dP + (1 + k) M(e) P`` (Lin Eq. 12).

    Parameters
    ----------
    params : array_like, shape (..., 7)
        ``(dx_mm, dy_mm, dz_mm, k, ex_rad, ey_rad, ez_rad)``, the order of the
        paper's vector B (Eq. 16); ``k`` is the dimensionless scale change.
    points_mm : array_like, shape (..., N, 3)
    convention : {"position_vector", "coordinate_frame"}

    Returns
    -------
    ndarray, shape (..., N, 3)
    """
    b = _trailing(params, (7,), "params")
    p = _points(points_mm, "points_mm")
    m = helmert_matrix(b[..., 4:], convention)
    return b[..., None, :3] + (1.0 + b[..., 3])[..., None, None] * np.einsum(
        "...ij,...nj->...ni", m, p
    )


@dataclass(frozen=True)
class HelmertFit:
    """Result of :func:`helmert_fit`.

    Attributes
    ----------
    params : ndarray, shape (..., 7)
        ``(dx_mm, dy_mm, dz_mm, k, ex_rad, ey_rad, ez_rad)``.
    covariance : ndarray, shape (..., 7, 7)
        ``sigma^2 (M^T M)^-1``, with ``sigma`` the given a-priori point sigma or,
        if none, the a-posteriori one from the residuals (NaN with no redundancy).
    rms_mm : ndarray, shape (...)
        RMS of the 3N linearised residuals.
    dof : int
        Redundancy ``3N - 7``.
    """

    params: FloatArray
    covariance: FloatArray
    rms_mm: FloatArray
    dof: int

    @property
    def sigma(self) -> FloatArray:
        """One-sigma of each parameter, shape (..., 7)."""
        return np.sqrt(np.diagonal(self.covariance, axis1=-2, axis2=-1))


def helmert_design_matrix(points_mm: ArrayLike, convention: HelmertConvention) -> FloatArray:
    """Design matrix M of Lin et al. Eq. 15-16 for points ``(..., N, 3)``: ``(..., 3N, 7)``.

    Rows ``3i..3i+2`` belong to point i; for ``"coordinate_frame"`` they are
    exactly the paper's ``m_i``. For ``"position_vector"`` the rotation columns
    change sign.
    """
    p = _points(points_mm, "points_mm")
    sign = _convention_sign(convention)
    n = p.shape[-2]
    m = np.zeros((*p.shape[:-2], n, 3, 7))
    m[..., 0, 0] = m[..., 1, 1] = m[..., 2, 2] = 1.0
    m[..., :, 3] = p  # scale column: (X, Y, Z)
    # Rotation columns: the coefficient of e in the small-angle term, which is
    # +-[e]x P = -+[P]x e.
    m[..., :, 4:] = -sign * skew(p)
    return m.reshape(*p.shape[:-2], 3 * n, 7)


def helmert_fit(
    src_mm: ArrayLike,
    dst_mm: ArrayLike,
    convention: HelmertConvention,
    *,
    sigma_mm: float | None = None,
) -> HelmertFit:
    """Linearised least-squares seven-parameter fit (Lin et al. 2022, Eq. 15-17).

    Solves ``dst - src = M B`` for ``B = (dX, dY, dZ, k, eX, eY, eZ)`` by
    ``B = (M^T M)^-1 M^T A`` (Eq. 17). The linearisation drops the products
    ``k * e`` and all second-order rotation terms: the fit is exact only for
    infinitesimal rotations. Its bias at finite angles is the point of
    comparison with :func:`umeyama` (see docs/conventions.md).

    Parameters
    ----------
    src_mm, dst_mm : array_like, shape (..., N, 3)
        N >= 3 non-collinear points.
    convention : {"position_vector", "coordinate_frame"}
    sigma_mm : float, optional
        A-priori one-sigma of each coordinate of ``dst``; default: estimated.

    Returns
    -------
    HelmertFit
    """
    src, dst = _point_pairs(src_mm, dst_mm)
    n = src.shape[-2]
    if n < 3:
        raise ShapeError(f"helmert_fit: need at least 3 points, got {n}")
    m = helmert_design_matrix(src, convention)
    a = (dst - src).reshape(*src.shape[:-2], 3 * n)
    mtm = np.swapaxes(m, -1, -2) @ m
    if np.any(np.linalg.cond(mtm) > 1e14):
        raise InputError("helmert_fit: points are collinear or coincident (M^T M singular)")
    # solve with an explicit trailing column: numpy treats a stacked right-hand
    # side of ndim > 1 as a matrix, not a batch of vectors.
    b = np.linalg.solve(mtm, np.einsum("...ki,...k->...i", m, a)[..., None])[..., 0]
    r = a - np.einsum("...ki,...i->...k", m, b)
    dof = 3 * n - 7
    rss = np.sum(r**2, axis=-1)
    if sigma_mm is not None:
        s2 = np.full(rss.shape, float(sigma_mm) ** 2)
    elif dof > 0:
        s2 = rss / dof
    else:
        s2 = np.full(rss.shape, np.nan)
    cov = s2[..., None, None] * np.linalg.inv(mtm)
    return HelmertFit(b, cov, np.sqrt(rss / (3 * n)), dof)
