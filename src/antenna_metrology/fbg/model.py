"""From surface strains to leg end-node displacements and the fixed platform's pose.

Surface strain of a sensor at ``(x, theta, beta)`` on a circular leg of radius
R (Zhao et al. Eq. 8, free surface, ``c = cos beta``, ``s = sin beta``):

    eps = (c^2 - nu s^2)(e1 + R sin(theta) e2 + R cos(theta) e3)
          + s c (cos(theta) e4 - sin(theta) e5 + R e6)

(the printed matrix row of Eq. 8 has ``+ e5``; its expanded line, and the
kinematics, give ``- e5``). Two ways to section strains:

``"end-load"`` (Eq. 11-13, default): for end loads ``e1 = a1``, ``e2 = a2 x + a4``,
``e3 = a3 x + a5``, ``e4 = m a2``, ``e5 = m a3``, ``e6 = a6`` with
``m = E I / (k^2 G A)`` (Eq. 12's matrix; its Eq. 11 prints ``e5 = a3 x + a5``,
a slip); six parameters fitted by least squares to any number >= 6 of sensors.

``"station"``: the six section strains at each station directly from >= 6
sensors at that station (Eq. 8 alone, no load assumption).

The whole chain (sensors -> section strains -> iFEM -> end node -> global ->
platform pose) is linear and precomputed per leg (:class:`LegModel`); a broken
sensor selects the operator rebuilt without it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.models import FbgSection, Leg
from ..errors import InputError
from .ifem import leg_operator

__all__ = ["LegModel", "PlatformModel", "surface_row"]

FloatArray = NDArray[np.float64]
#: A leg whose strain-to-parameter map has a condition number above this is
#: treated as unobservable (with strains in the 1e-6 range and noise 1e-6, a
#: condition of 1e6 already means no digit survives).
COND_UNOBSERVABLE = 1e6


def surface_row(
    theta_deg: ArrayLike, beta_deg: ArrayLike, radius_mm: float, poisson: float
) -> FloatArray:
    """Rows ``T`` with ``eps = T @ (e1..e6)``, shape (..., 6)."""
    th = np.deg2rad(np.asarray(theta_deg, dtype=float))
    be = np.deg2rad(np.asarray(beta_deg, dtype=float))
    c, s = np.cos(be), np.sin(be)
    ax = c * c - poisson * s * s
    sc = s * c
    return np.stack(
        [
            ax,
            ax * np.sin(th) * radius_mm,
            ax * np.cos(th) * radius_mm,
            sc * np.cos(th),
            -sc * np.sin(th),
            sc * radius_mm,
        ],
        axis=-1,
    )


def end_load_basis(x_mm: ArrayLike, m_mm2: float) -> FloatArray:
    """``T1(x)`` of Eq. 12: section strains from ``(a1..a6)``, shape (..., 6, 6)."""
    x = np.asarray(x_mm, dtype=float)
    t1 = np.zeros((*x.shape, 6, 6))
    t1[..., 0, 0] = 1.0
    t1[..., 1, 1], t1[..., 1, 3] = x, 1.0
    t1[..., 2, 2], t1[..., 2, 4] = x, 1.0
    t1[..., 3, 1] = m_mm2
    t1[..., 4, 2] = m_mm2
    t1[..., 5, 5] = 1.0
    return t1


@dataclass
class LegModel:
    """One leg: sensors, iFEM operator, local frame.

    Attributes
    ----------
    name : str
    sensor_names : list of str, length m
    x_mm, theta_deg, beta_deg : ndarray, shape (m,)
    local2global : ndarray, shape (3, 3)
        Columns: local x, y, z in the global frame.
    base_mm, end_mm : ndarray, shape (3,)
    """

    name: str
    leg: Leg
    sensor_names: list[str]
    x_mm: FloatArray
    theta_deg: FloatArray
    beta_deg: FloatArray
    poisson: float
    m_mm2: float
    strain_model: str = "end-load"
    e_mpa: float = 73000.0
    shear_rigidity: float = 1.0  # k^2 G A, N
    local2global: FloatArray = field(init=False)
    _ops: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.local2global = self.leg.local2global()
        self.base_mm = np.asarray(self.leg.base_mm, dtype=float)
        self.end_mm = np.asarray(self.leg.end_mm, dtype=float)
        self._ifem = leg_operator(
            self.leg.length_mm, self.leg.n_elements, self.leg.element, radius_mm=self.leg.radius_mm
        )

    # ------------------------------------------------------------------ maps

    def sensor_matrix(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """Strains of the (used) sensors from the end-load parameters, (m', 6)."""
        use = np.ones(len(self.x_mm), bool) if mask is None else mask
        rows = surface_row(
            self.theta_deg[use], self.beta_deg[use], self.leg.radius_mm, self.poisson
        )
        t1 = end_load_basis(self.x_mm[use], self.m_mm2)
        return np.einsum("mk,mkj->mj", rows, t1)

    def condition(self, mask: NDArray[np.bool_] | None = None) -> float:
        """Condition number of the strain map with columns scaled to unit norm
        (units of a1..a6 differ); inf when singular or fewer than 6 sensors."""
        if self.strain_model == "station":
            return max(self._station_conditions(mask).values(), default=np.inf)
        m = self.sensor_matrix(mask)
        if m.shape[0] < 6:
            return np.inf
        norms = np.linalg.norm(m, axis=0)
        if np.any(norms == 0):
            return np.inf
        sv = np.linalg.svd(m / norms, compute_uv=False)
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf

    def _station_conditions(self, mask):
        use = np.ones(len(self.x_mm), bool) if mask is None else mask
        out = {}
        for x in np.unique(self.x_mm[use]):
            sel = use & (self.x_mm == x)
            rows = surface_row(
                self.theta_deg[sel], self.beta_deg[sel], self.leg.radius_mm, self.poisson
            )
            if rows.shape[0] < 6:
                out[float(x)] = np.inf
                continue
            norms = np.linalg.norm(rows, axis=0)
            sv = np.linalg.svd(rows / np.where(norms > 0, norms, 1), compute_uv=False)
            out[float(x)] = float(sv[0] / sv[-1]) if sv[-1] > 0 and norms.all() else np.inf
        return out

    def section_operator(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """Section strains at the iFEM points from the used sensors' strains: (6P, m')."""
        x_pts, _ = self._ifem
        use = np.ones(len(self.x_mm), bool) if mask is None else mask
        if self.strain_model == "end-load":
            p_from_eps = np.linalg.pinv(self.sensor_matrix(use))  # (6, m')
            t1 = end_load_basis(x_pts, self.m_mm2)  # (P, 6, 6)
            return np.einsum("pij,jm->pim", t1, p_from_eps).reshape(-1, p_from_eps.shape[1])
        # station form: e at each station, then linear interpolation in x
        stations = np.unique(self.x_mm[use])
        if stations.size < 2:
            raise InputError(f"leg {self.name}: the station form needs two stations")
        idx = np.flatnonzero(use)
        per_station = np.zeros((stations.size, 6, idx.size))
        for k, x in enumerate(stations):
            sel = self.x_mm[idx] == x
            rows = surface_row(
                self.theta_deg[idx[sel]], self.beta_deg[idx[sel]], self.leg.radius_mm, self.poisson
            )
            per_station[k][:, sel] = np.linalg.pinv(rows)
        # linear fit through the stations (end loads make e1..e6 at most linear)
        a = np.column_stack([np.ones(stations.size), stations])
        fit = np.linalg.pinv(a)  # (2, S)
        at = np.column_stack([np.ones(x_pts.size), x_pts]) @ fit  # (P, S)
        return np.einsum("ps,sim->pim", at, per_station).reshape(-1, idx.size)

    def particular_strains(self, x_mm: FloatArray) -> FloatArray:
        """Section strains per unit uniform load ``q`` (N/mm, local axes) along the leg,
        the particular part beyond the end-load model: (len(x), 6, 3).

        From the free body of ``[0, x]``: ``N = -q_x x``, ``V = -q x``,
        ``My = -q_z x^2/2``, ``Mz = q_y x^2/2`` (vector components; the end-load
        terms are the homogeneous part and stay in ``a1..a6``).
        """
        r = self.leg.radius_mm
        area, inertia = np.pi * r**2, np.pi * r**4 / 4
        e = self.e_mpa
        ks = self.shear_rigidity
        x = np.asarray(x_mm, dtype=float)
        out = np.zeros((x.size, 6, 3))
        out[:, 0, 0] = -x / (e * area)
        out[:, 1, 2] = -(x**2) / 2 / (e * inertia)  # e2 = My / EI
        out[:, 2, 1] = -(x**2) / 2 / (e * inertia)  # e3 = -Mz / EI
        out[:, 3, 2] = -x / ks  # e4 = Vz / (k^2 G A)
        out[:, 4, 1] = -x / ks  # e5 = Vy / (k^2 G A)
        return out

    def load_operator(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """End-node displacement per unit uniform load, global in and out: (6, 3).

        Added to ``end_operator @ eps`` when the legs carry a known distributed
        load (their own weight as the elevation changes): the particular
        section strains are removed from the sensors before the end-load fit
        and added back at the iFEM points.
        """
        key = ("q", None if mask is None else mask.tobytes())
        if key not in self._ops:
            use = np.ones(len(self.x_mm), bool) if mask is None else mask
            x_pts, op = self._ifem
            rows = surface_row(
                self.theta_deg[use], self.beta_deg[use], self.leg.radius_mm, self.poisson
            )
            eps_q = np.einsum("mk,mkq->mq", rows, self.particular_strains(self.x_mm[use]))
            e_pts = self.particular_strains(x_pts).reshape(-1, 3)
            sec = self.section_operator(mask)
            nodal = op @ (e_pts - sec @ eps_q)
            lam = np.zeros((6, 6))
            lam[:3, :3] = lam[3:, 3:] = self.local2global
            self._ops[key] = lam @ nodal[-6:] @ self.local2global.T
        return self._ops[key]

    def end_operator(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """End-node displacement and rotation in the global frame from the used
        sensors' strains: (6, m'): ``[dx, dy, dz (mm), rx, ry, rz (rad)]``."""
        key = None if mask is None else mask.tobytes()
        if key not in self._ops:
            _, op = self._ifem
            nodal = op @ self.section_operator(mask)  # (6 (n+1), m')
            end_local = nodal[-6:]
            lam = np.zeros((6, 6))
            lam[:3, :3] = lam[3:, 3:] = self.local2global
            self._ops[key] = lam @ end_local
        return self._ops[key]


@dataclass
class PlatformModel:
    """The four (or more) legs joined at the fixed platform (Eq. 14-15, 18)."""

    legs: list[LegModel]
    sensor_names: list[str]
    sensor_leg: NDArray[np.int64]
    density_kg_m3: float = 0.0
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_config(cls, fbg: FbgSection, strain_model: str = "end-load") -> PlatformModel:
        mat = fbg.material
        g = mat.youngs_modulus_mpa / (2 * (1 + mat.poisson_ratio))
        legs, names, leg_of = [], [], []
        for i, leg in enumerate(fbg.legs):
            sens = [s for s in fbg.sensors if s.leg == leg.name]
            x = np.array([s.x_mm if s.x_mm is not None else s.x_frac * leg.length_mm for s in sens])
            r = leg.radius_mm
            area, inertia = np.pi * r**2, np.pi * r**4 / 4
            m = mat.youngs_modulus_mpa * inertia / (mat.shear_correction * g * area)
            legs.append(
                LegModel(
                    leg.name,
                    leg,
                    [s.name for s in sens],
                    x,
                    np.array([s.theta_deg for s in sens]),
                    np.array([s.beta_deg for s in sens]),
                    mat.poisson_ratio,
                    m,
                    strain_model,
                    mat.youngs_modulus_mpa,
                    mat.shear_correction * g * area,
                )
            )
            names += [s.name for s in sens]
            leg_of += [i] * len(sens)
        return cls(legs, names, np.array(leg_of, dtype=np.int64), mat.density_kg_m3)

    def linear_operator(self) -> FloatArray:
        """Platform displacement to first order, (6, m): ``[dU (mm), rotation (deg)]``.

        The least-squares small rigid motion ``delta_j = dU + theta x p_j`` of
        the end nodes, composed with every leg's end operator: one matrix from
        all strains to the pose, for the fast path. Its error against the rigid
        fit is second order (``theta^2 |p| / 2``: 0.01 mm at 0.27 deg over 1 m).
        """
        if "lin" not in self._cache:
            p = self.end_points_mm
            rows = []
            for pj in p:
                # delta = dU + theta x p = dU - [p]x theta
                px = np.array([[0, -pj[2], pj[1]], [pj[2], 0, -pj[0]], [-pj[1], pj[0], 0]])
                rows.append(np.hstack([np.eye(3), -px]))
            a = np.vstack(rows)  # (3J, 6)
            end = np.zeros((3 * len(self.legs), len(self.sensor_names)))
            for j, leg in enumerate(self.legs):
                cols = np.flatnonzero(self.sensor_leg == j)
                end[3 * j : 3 * j + 3, cols] = leg.end_operator()[:3]
            g = np.linalg.pinv(a) @ end
            g[3:] = np.rad2deg(g[3:])
            self._cache["lin"] = g
        return self._cache["lin"]

    @property
    def end_points_mm(self) -> FloatArray:
        """Initial end-node positions, (J, 3)."""
        return np.array([leg.end_mm for leg in self.legs])
