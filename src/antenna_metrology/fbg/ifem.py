"""Inverse frame elements (iFEM, Timoshenko kinematics): Gherlone et al. 2012, Zhao et al. Eq. 1-7.

Local x along the member, y and z principal axes (docs/fbg.md; the derivation
agrees with ``shared/notes/ifem-formulation.md``):

* displacements ``u_x = u + z ty - y tz``, ``u_y = v - z tx``, ``u_z = w + y tx``;
* section strains ``e1 = u'``, ``e2 = ty'``, ``e3 = -tz'``, ``e4 = w' + ty``,
  ``e5 = v' - tz``, ``e6 = tx'``; nodal DOF order ``[u, v, w, tx, ty, tz]``.

``"linear"`` (12 DOF): every section strain constant over the element.
``"higher-order"`` (12 + 4 interior DOF condensed out): e1, e2, e3, e6 linear
and e4, e5 constant; exact for a member loaded only at its ends.

The element is the weighted least-squares fit of Eq. 4-7,
``Phi = sum_k w_k (L/n) sum_i (B_k(x_i) q - e_k(x_i))^2``; everything is linear,
so a leg's whole solve is a constant matrix from section strains to nodal
displacements (:func:`leg_operator`).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["ElementKind", "b_matrix", "leg_operator"]

ElementKind = Literal["linear", "higher-order"]
FloatArray = NDArray[np.float64]


def b_matrix(xi: float, length_mm: float, kind: ElementKind) -> FloatArray:
    """Section strains per element DOF (Zhao et al. Eq. 2-3, the element's ``B``).

    Parameters
    ----------
    xi : float
        Position in the element, ``xi = 2 x / L - 1`` in [-1, 1].
    length_mm : float
        Element length ``L`` (mm).
    kind : {"linear", "higher-order"}

    Returns
    -------
    ndarray, shape (6, 12) or (6, 16)
        ``(e1..e6) = B @ q``. Columns: node 1 ``[u, v, w (mm), tx, ty, tz (rad)]``,
        node 2 the same, then (higher order) the interior ``[du, dtx, dty, dtz]``.

    Raises
    ------
    ValueError
        An unknown ``kind``.
    """
    el = length_mm
    n = 12 if kind == "linear" else 16
    b = np.zeros((6, n))
    # node DOF indices
    u1, v1, w1, tx1, ty1, tz1 = range(6)
    u2, v2, w2, tx2, ty2, tz2 = range(6, 12)
    b[0, u1], b[0, u2] = -1 / el, 1 / el
    b[1, ty1], b[1, ty2] = -1 / el, 1 / el
    b[2, tz1], b[2, tz2] = 1 / el, -1 / el
    b[3, w1], b[3, w2], b[3, ty1], b[3, ty2] = -1 / el, 1 / el, 0.5, 0.5
    b[4, v1], b[4, v2], b[4, tz1], b[4, tz2] = -1 / el, 1 / el, -0.5, -0.5
    b[5, tx1], b[5, tx2] = -1 / el, 1 / el
    if kind == "higher-order":
        du, dtx, dty, dtz = range(12, 16)
        b[0, du] = -4 * xi / el
        b[5, dtx] = -4 * xi / el
        b[1, dty] = -4 * xi / el
        b[3, dty] = 2.0 / 3.0
        b[2, dtz] = 4 * xi / el
        b[4, dtz] = -2.0 / 3.0
    elif kind != "linear":
        raise ValueError(f"element kind: expected 'linear' or 'higher-order', got {kind!r}")
    return b


def _element_normal(
    length_mm: float, kind: ElementKind, xi_points: FloatArray, weights: FloatArray
):
    """Element matrices ``k = sum_i (L/n) B^T W B`` and ``f``-map ``sum_i (L/n) B^T W``.

    Returns k (n, n) and g (n, 6 * len(xi)): ``f = g @ e_stack`` with the
    section strains of the points stacked point by point.
    """
    npts = len(xi_points)
    bs = [b_matrix(x, length_mm, kind) for x in xi_points]
    w = np.diag(weights)
    k = sum(b.T @ w @ b for b in bs) * (length_mm / npts)
    g = np.concatenate([b.T @ w for b in bs], axis=1) * (length_mm / npts)
    return k, g


def _condense(k: FloatArray, g: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Static condensation of the interior DOF (the last 4): ``k_aa - k_ab k_bb^-1 k_ba``."""
    kaa, kab, kbb = k[:12, :12], k[:12, 12:], k[12:, 12:]
    ga, gb = g[:12], g[12:]
    x = np.linalg.solve(kbb, np.column_stack([kab.T, gb]))
    return kaa - kab @ x[:, :12], ga - kab @ x[:, 12:]


def leg_operator(
    length_mm: float,
    n_elements: int,
    kind: ElementKind,
    *,
    points_per_element: int = 2,
    radius_mm: float = 1.0,
) -> tuple[FloatArray, FloatArray]:
    """The leg's iFEM as linear maps, clamped at x = 0 (Zhao et al. Eq. 4-7).

    Section strains are given at ``points_per_element`` Gauss points of each
    element (positions returned). Curvature rows (e2, e3, e6 are 1/length) are
    weighted by ``radius_mm^2`` so that all six compare as strains.

    Parameters
    ----------
    length_mm : float
        Leg length (mm).
    n_elements : int
        Elements along the leg.
    kind : {"linear", "higher-order"}
    points_per_element : int
        Gauss points per element where the section strains are sampled.
    radius_mm : float
        Leg radius (mm), for the curvature weights.

    Returns
    -------
    x_mm : ndarray, shape (P,)
        Positions where the section strains are needed, P = n_elements * ppe.
    op : ndarray, shape (6 * (n_elements + 1), 6 * P)
        Nodal displacements ``[u, v, w, tx, ty, tz]`` of every node (node 0 the
        clamped base, zero) from the section strains at ``x_mm`` stacked as
        ``[e1..e6 at x_0, e1..e6 at x_1, ...]``.
    """
    el = length_mm / n_elements
    xi, _ = np.polynomial.legendre.leggauss(points_per_element)
    weights = np.array([1.0, radius_mm**2, radius_mm**2, 1.0, 1.0, radius_mm**2])
    k, g = _element_normal(el, kind, xi, weights)
    if kind == "higher-order":
        k, g = _condense(k, g)
    ndof = 6 * (n_elements + 1)
    npts = n_elements * points_per_element
    kk = np.zeros((ndof, ndof))
    gg = np.zeros((ndof, 6 * npts))
    for e in range(n_elements):
        dofs = slice(6 * e, 6 * e + 12)
        kk[dofs, dofs] += k
        gg[dofs, 6 * points_per_element * e : 6 * points_per_element * (e + 1)] += g
    free = slice(6, ndof)  # node 0 clamped
    op = np.zeros((ndof, 6 * npts))
    op[free] = np.linalg.solve(kk[free, free], gg[free])
    x_mm = ((np.arange(n_elements)[:, None] + (xi[None, :] + 1) / 2) * el).ravel()
    return x_mm, op
