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

The configuration's ``[fbg]`` section is read only by the ``from_config``
constructors, which compile it into the plain frozen dataclasses below
(:class:`LegGeometry`, :class:`LegModel`, :class:`PlatformModel`); the algorithms
take those.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from .gravity import STANDARD_GRAVITY_M_S2, gravity_change
from .ifem import ElementKind, leg_operator

if TYPE_CHECKING:
    from ..config.models import FbgSection, Leg

__all__ = [
    "COND_UNOBSERVABLE",
    "STRAIN_MODELS",
    "LegGeometry",
    "LegModel",
    "PlatformModel",
    "StrainModel",
    "end_load_basis",
    "leg_frame",
    "surface_row",
]

FloatArray = NDArray[np.float64]
StrainModel = Literal["end-load", "station"]
#: The section-strain forms (module docstring).
STRAIN_MODELS: tuple[str, ...] = ("end-load", "station")
#: A leg whose strain-to-parameter map has a condition number above this is
#: treated as unobservable (with strains in the 1e-6 range and noise 1e-6, a
#: condition of 1e6 already means no digit survives).
COND_UNOBSERVABLE = 1e6


def surface_row(
    theta_deg: ArrayLike, beta_deg: ArrayLike, radius_mm: float, poisson: float
) -> FloatArray:
    """Surface strain of a sensor from the six section strains (Zhao et al. Eq. 8).

    Parameters
    ----------
    theta_deg, beta_deg : array_like, shape (...)
        Sensor position around the leg (from local +y towards +z) and its angle
        to the leg axis (deg).
    radius_mm : float
        Leg radius (mm).
    poisson : float
        Poisson ratio of the leg (the free surface's transverse strain).

    Returns
    -------
    ndarray, shape (..., 6)
        Rows ``T`` with ``eps = T @ (e1, ..., e6)``; ``e2, e3, e6`` are curvatures
        (1/mm), the others dimensionless.
    """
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
    """Section strains from the end-load parameters (Zhao et al. Eq. 11-12, ``T1(x)``).

    Parameters
    ----------
    x_mm : array_like, shape (...)
        Positions along the leg from its base (mm).
    m_mm2 : float
        ``E I / (k^2 G A)`` (mm^2): couples the shear strains to the bending
        parameters (``e4 = m a2``, ``e5 = m a3``).

    Returns
    -------
    ndarray, shape (..., 6, 6)
        ``(e1..e6) = T1(x) @ (a1..a6)``.
    """
    x = np.asarray(x_mm, dtype=float)
    t1 = np.zeros((*x.shape, 6, 6))
    t1[..., 0, 0] = 1.0
    t1[..., 1, 1], t1[..., 1, 3] = x, 1.0
    t1[..., 2, 2], t1[..., 2, 4] = x, 1.0
    t1[..., 3, 1] = m_mm2
    t1[..., 4, 2] = m_mm2
    t1[..., 5, 5] = 1.0
    return t1


def leg_frame(base_mm: ArrayLike, end_mm: ArrayLike, y_axis: ArrayLike) -> FloatArray:
    """The leg's local frame in the global frame (docs/conventions.md, Eq. 14-15).

    Parameters
    ----------
    base_mm, end_mm : array_like, shape (3,)
        Base and end node, global (mm).
    y_axis : array_like, shape (3,)
        Local y direction, perpendicular to the leg (any length).

    Returns
    -------
    ndarray, shape (3, 3)
        ``leg2global`` rotation: columns are the local x (base to end), y and
        ``z = x cross y`` in global coordinates (the direction cosines of Eq. 15).
    """
    base, end, y = (np.asarray(v, dtype=float) for v in (base_mm, end_mm, y_axis))
    for name, v in (("base_mm", base), ("end_mm", end), ("y_axis", y)):
        if v.shape != (3,):
            raise ShapeError(f"{name}: expected shape (3,), got {v.shape}")
    with np.errstate(over="ignore"):  # an overflowing difference is refused below
        x = end - base
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise InputError(
            f"leg frame: expected finite nodes and y_axis, got end - base {x.tolist()} and "
            f"y_axis {y.tolist()} (a difference beyond 1.8e308 mm overflows)"
        )
    x, y = _unit(x), _unit(y)
    if x is None or y is None:
        raise InputError("leg frame: end_mm must differ from base_mm and y_axis be non-zero")
    return np.column_stack([x, y, np.cross(x, y)])


def _unit(v: FloatArray) -> FloatArray | None:
    """``v / |v|`` for any finite vector; None for the zero vector.

    ``np.linalg.norm`` squares: it overflows above ~1.3e154 and underflows below
    ~1e-154. Outside ``[1e-150, 1e150]`` the norm is taken of ``v`` scaled by its
    largest component; inside, ``np.linalg.norm`` as before (the same bits: the
    models' numbers do not move).
    """
    big = float(np.max(np.abs(v)))
    if big == 0.0:
        return None
    if 1e-150 <= big <= 1e150:
        return v / np.linalg.norm(v)
    w = v / big
    return w / np.sqrt(w @ w)


@dataclass(frozen=True, eq=False)
class LegGeometry:
    """A leg's geometry and discretisation, compiled from ``[[fbg.legs]]``.

    Attributes
    ----------
    name : str
    base_mm, end_mm : ndarray, shape (3,)
        Clamped base and end node in the global frame (mm).
    local2global : ndarray, shape (3, 3)
        ``leg2global`` rotation, columns the local x, y, z axes (:func:`leg_frame`).
    radius_mm : float
        Radius of the solid circular section (mm).
    n_elements : int
        Inverse frame elements along the leg.
    element : {"linear", "higher-order"}
        The inverse element (:mod:`.ifem`).
    """

    name: str
    base_mm: FloatArray
    end_mm: FloatArray
    local2global: FloatArray
    radius_mm: float
    n_elements: int = 1
    element: ElementKind = "higher-order"

    @classmethod
    def from_config(cls, leg: Leg) -> LegGeometry:
        """Compile one ``[[fbg.legs]]`` entry."""
        return cls(
            str(leg.name),
            np.asarray(leg.base_mm, dtype=float),
            np.asarray(leg.end_mm, dtype=float),
            leg_frame(leg.base_mm, leg.end_mm, leg.y_axis),
            float(leg.radius_mm),
            int(leg.n_elements),
            leg.element,
        )

    @property
    def length_mm(self) -> float:
        """Length from the base to the end node (mm)."""
        return float(np.linalg.norm(self.end_mm - self.base_mm))

    @property
    def area_mm2(self) -> float:
        """Section area ``pi R^2`` (mm^2)."""
        return float(np.pi * self.radius_mm**2)

    @property
    def inertia_mm4(self) -> float:
        """Second moment of area ``pi R^4 / 4`` (mm^4)."""
        return float(np.pi * self.radius_mm**4 / 4)


def _lam(local2global: FloatArray) -> FloatArray:
    """Block-diagonal (6, 6) rotation of displacement and rotation vectors."""
    lam = np.zeros((6, 6))
    lam[:3, :3] = lam[3:, 3:] = local2global
    return lam


@dataclass(frozen=True, eq=False)
class LegModel:
    """One leg's sensors, strain model and iFEM operators (Zhao et al. Eq. 1-13).

    Built by :meth:`PlatformModel.from_config`; the linear operators are cached
    per pattern of working sensors.

    Attributes
    ----------
    name : str
    geometry : LegGeometry
    sensor_names : tuple of str, length m
    x_mm, theta_deg, beta_deg : ndarray, shape (m,)
        Sensor positions: along the leg from the base (mm), around it from local
        +y towards +z (deg), angle to the axis (deg).
    poisson : float
    m_mm2 : float
        ``E I / (k^2 G A)`` (mm^2), Eq. 12.
    strain_model : {"end-load", "station"}
    e_mpa : float
        Young's modulus (MPa = N/mm^2).
    shear_rigidity_n : float
        ``k^2 G A`` (N).
    density_kg_m3 : float
        Leg density, for the self-weight term.
    """

    name: str
    geometry: LegGeometry
    sensor_names: tuple[str, ...]
    x_mm: FloatArray
    theta_deg: FloatArray
    beta_deg: FloatArray
    poisson: float
    m_mm2: float
    strain_model: StrainModel = "end-load"
    e_mpa: float = 73000.0
    shear_rigidity_n: float = 1.0
    density_kg_m3: float = 0.0
    _ops: dict = field(default_factory=dict, repr=False)
    _ifem: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.strain_model not in STRAIN_MODELS:
            raise InputError(
                f"strain model: expected one of {list(STRAIN_MODELS)}, got {self.strain_model!r}"
            )
        m = len(self.sensor_names)
        for k in ("x_mm", "theta_deg", "beta_deg"):
            v = np.asarray(getattr(self, k), dtype=float)
            if v.shape != (m,):
                raise ShapeError(f"leg {self.name}: {k}: expected shape ({m},), got {v.shape}")
            object.__setattr__(self, k, v)
        g = self.geometry
        object.__setattr__(
            self,
            "_ifem",
            leg_operator(g.length_mm, g.n_elements, g.element, radius_mm=g.radius_mm),
        )

    # ----------------------------------------------------------- geometry

    @property
    def local2global(self) -> FloatArray:
        """``leg2global`` rotation, (3, 3)."""
        return self.geometry.local2global

    @property
    def base_mm(self) -> FloatArray:
        """Base node, global (mm), (3,)."""
        return self.geometry.base_mm

    @property
    def end_mm(self) -> FloatArray:
        """End node at rest, global (mm), (3,)."""
        return self.geometry.end_mm

    @property
    def radius_mm(self) -> float:
        """Leg radius (mm)."""
        return self.geometry.radius_mm

    @property
    def length_mm(self) -> float:
        """Leg length (mm)."""
        return self.geometry.length_mm

    def _use(self, mask: NDArray[np.bool_] | None) -> NDArray[np.bool_]:
        if mask is None:
            return np.ones(len(self.x_mm), bool)
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self.x_mm.shape:
            raise ShapeError(
                f"leg {self.name}: mask: expected shape {self.x_mm.shape}, got {mask.shape}"
            )
        return mask

    # ------------------------------------------------------------------ maps

    def sensor_matrix(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """Strains of the used sensors from the end-load parameters (Eq. 8 with Eq. 12).

        Parameters
        ----------
        mask : ndarray of bool, shape (m,), optional
            The working sensors (default all).

        Returns
        -------
        ndarray, shape (m', 6)
            ``eps = S @ (a1..a6)`` for the m' used sensors.
        """
        use = self._use(mask)
        rows = surface_row(self.theta_deg[use], self.beta_deg[use], self.radius_mm, self.poisson)
        t1 = end_load_basis(self.x_mm[use], self.m_mm2)
        return np.einsum("mk,mkj->mj", rows, t1)

    def condition(self, mask: NDArray[np.bool_] | None = None) -> float:
        """Condition number of the strain map (Sec. 2.3), columns scaled to unit norm.

        The units of ``a1..a6`` differ, hence the scaling. For the ``station``
        form: the worst station's Eq. 8 map.

        Parameters
        ----------
        mask : ndarray of bool, shape (m,), optional

        Returns
        -------
        float
            ``inf`` when singular or fewer than 6 sensors.
        """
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

    def redundancy(self, mask: NDArray[np.bool_] | None = None) -> int:
        """Sensors beyond the six the strain model needs (the residual's degrees of freedom).

        Parameters
        ----------
        mask : ndarray of bool, shape (m,), optional
            The working sensors (default all).

        Returns
        -------
        int
            ``m' - 6`` for the end-load form (0 when fewer); for the ``station``
            form 0 (each station is solved exactly; no residual is formed).
        """
        if self.strain_model == "station":
            return 0
        return max(0, int(self._use(mask).sum()) - 6)

    def _station_conditions(self, mask):
        use = self._use(mask)
        out = {}
        for x in np.unique(self.x_mm[use]):
            sel = use & (self.x_mm == x)
            rows = surface_row(
                self.theta_deg[sel], self.beta_deg[sel], self.radius_mm, self.poisson
            )
            if rows.shape[0] < 6:
                out[float(x)] = np.inf
                continue
            norms = np.linalg.norm(rows, axis=0)
            sv = np.linalg.svd(rows / np.where(norms > 0, norms, 1), compute_uv=False)
            out[float(x)] = float(sv[0] / sv[-1]) if sv[-1] > 0 and norms.all() else np.inf
        return out

    def section_operator(
        self, mask: NDArray[np.bool_] | None = None, x_points_mm: FloatArray | None = None
    ) -> FloatArray:
        """Section strains at the iFEM points from the used sensors' strains (Eq. 11-13).

        Parameters
        ----------
        mask : ndarray of bool, shape (m,), optional
        x_points_mm : ndarray, shape (P,), optional
            Where (mm from the base); default the leg's iFEM integration points.

        Returns
        -------
        ndarray, shape (6 P, m')
            ``[e1..e6 at x_0, e1..e6 at x_1, ...]`` from the m' used strains.
        """
        x_pts = self._ifem[0] if x_points_mm is None else np.asarray(x_points_mm, dtype=float)
        use = self._use(mask)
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
                self.theta_deg[idx[sel]], self.beta_deg[idx[sel]], self.radius_mm, self.poisson
            )
            per_station[k][:, sel] = np.linalg.pinv(rows)
        # linear fit through the stations (end loads make e1..e6 at most linear)
        a = np.column_stack([np.ones(stations.size), stations])
        fit = np.linalg.pinv(a)  # (2, S)
        at = np.column_stack([np.ones(x_pts.size), x_pts]) @ fit  # (P, S)
        return np.einsum("ps,sim->pim", at, per_station).reshape(-1, idx.size)

    def particular_strains(self, x_mm: ArrayLike) -> FloatArray:
        """Section strains per unit uniform load, the part beyond the end-load model.

        From the free body of ``[0, x]``: ``N = -q_x x``, ``V = -q x``,
        ``My = -q_z x^2/2``, ``Mz = q_y x^2/2`` (vector components; the end-load
        terms are the homogeneous part and stay in ``a1..a6``).

        Parameters
        ----------
        x_mm : array_like, shape (P,)

        Returns
        -------
        ndarray, shape (P, 6, 3)
            Section strains per load ``q`` (N/mm, local axes).
        """
        e = self.e_mpa
        ks = self.shear_rigidity_n
        area, inertia = self.geometry.area_mm2, self.geometry.inertia_mm4
        x = np.asarray(x_mm, dtype=float).reshape(-1)
        out = np.zeros((x.size, 6, 3))
        out[:, 0, 0] = -x / (e * area)
        out[:, 1, 2] = -(x**2) / 2 / (e * inertia)  # e2 = My / EI
        out[:, 2, 1] = -(x**2) / 2 / (e * inertia)  # e3 = -Mz / EI
        out[:, 3, 2] = -x / ks  # e4 = Vz / (k^2 G A)
        out[:, 4, 1] = -x / ks  # e5 = Vy / (k^2 G A)
        return out

    def particular_sensor_strains(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """The used sensors' strains per unit uniform load (the part beyond the end-load model).

        Parameters
        ----------
        mask : ndarray of bool, shape (m,), optional

        Returns
        -------
        ndarray, shape (m', 3)
            Strain per load ``q`` (N/mm, local axes).
        """
        use = self._use(mask)
        rows = surface_row(self.theta_deg[use], self.beta_deg[use], self.radius_mm, self.poisson)
        return np.einsum("mk,mkq->mq", rows, self.particular_strains(self.x_mm[use]))

    def self_weight_load(self, gravity_change_m_s2: ArrayLike) -> FloatArray:
        """The change of the leg's weight per length, global (N/mm).

        Parameters
        ----------
        gravity_change_m_s2 : array_like, shape (..., 3)

        Returns
        -------
        ndarray, shape (..., 3)
            ``rho A dg`` (N/mm).
        """
        dg = np.asarray(gravity_change_m_s2, dtype=float)
        return self.density_kg_m3 * 1e-9 * self.geometry.area_mm2 * dg

    def _nodal(self, mask, n_elements: int | None):
        """Nodal displacements (local) of every node from strains and from unit loads."""
        key = ("nodal", None if mask is None else np.asarray(mask, bool).tobytes(), n_elements)
        if key not in self._ops:
            g = self.geometry
            if n_elements is None or n_elements == g.n_elements:
                x_pts, op = self._ifem
            else:
                x_pts, op = leg_operator(g.length_mm, n_elements, g.element, radius_mm=g.radius_mm)
            use = self._use(mask)
            sec = self.section_operator(mask, x_pts)
            rows = surface_row(
                self.theta_deg[use], self.beta_deg[use], self.radius_mm, self.poisson
            )
            eps_q = np.einsum("mk,mkq->mq", rows, self.particular_strains(self.x_mm[use]))
            e_pts = self.particular_strains(x_pts).reshape(-1, 3)
            self._ops[key] = (op @ sec, op @ (e_pts - sec @ eps_q))
        return self._ops[key]

    def end_operator(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """End-node displacement and rotation, global, from the used sensors' strains.

        Parameters
        ----------
        mask : ndarray of bool, shape (m,), optional

        Returns
        -------
        ndarray, shape (6, m')
            ``[dx, dy, dz (mm), rx, ry, rz (rad, small-rotation vector)]`` per strain.
        """
        key = ("end", None if mask is None else np.asarray(mask, bool).tobytes())
        if key not in self._ops:
            _, op = self._ifem
            nodal = op @ self.section_operator(mask)  # (6 (n+1), m')
            self._ops[key] = _lam(self.local2global) @ nodal[-6:]
        return self._ops[key]

    def load_operator(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """End-node displacement per unit uniform load, global in and out.

        Added to ``end_operator @ eps`` when the legs carry a known distributed
        load (their own weight as the elevation changes): the particular
        section strains are removed from the sensors before the end-load fit
        and added back at the iFEM points.

        Parameters
        ----------
        mask : ndarray of bool, shape (m,), optional
            The leg's sensors in use (a lost one False); all by default.

        Returns
        -------
        ndarray, shape (6, 3)
            ``[dx, dy, dz (mm), rx, ry, rz (rad)]`` per load ``q`` (N/mm, global).
        """
        key = ("q", None if mask is None else np.asarray(mask, bool).tobytes())
        if key not in self._ops:
            _, nodal = self._nodal(mask, None)
            self._ops[key] = _lam(self.local2global) @ nodal[-6:] @ self.local2global.T
        return self._ops[key]

    def deflection_operators(
        self, n_elements: int, mask: NDArray[np.bool_] | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The iFEM displacement field along the leg, at ``n_elements + 1`` nodes.

        The same strain model and element kind as the leg's own iFEM, on a finer
        mesh (for the higher-order element the end node is the same: it is
        exact for end loads).

        Parameters
        ----------
        n_elements : int
            Elements of the finer mesh, >= 1.
        mask : ndarray of bool, shape (m,), optional
            The leg's sensors in use (a lost one False); all by default.

        Returns
        -------
        x_mm : ndarray, shape (N,)
            Node positions from the base (mm), ``N = n_elements + 1``.
        from_strain : ndarray, shape (N, 6, m')
            Local nodal ``[u, v, w (mm), tx, ty, tz (rad)]`` per used strain.
        from_load : ndarray, shape (N, 6, 3)
            The same per unit uniform load (N/mm, local axes).
        """
        if n_elements < 1:
            raise InputError(f"n_elements: expected >= 1, got {n_elements}")
        op_e, op_q = self._nodal(mask, n_elements)
        x = np.linspace(0.0, self.length_mm, n_elements + 1)
        return x, op_e.reshape(n_elements + 1, 6, -1), op_q.reshape(n_elements + 1, 6, 3)


@dataclass(frozen=True, eq=False)
class PlatformModel:
    """The legs joined at the fixed platform (Zhao et al. Eq. 14-15, 18), compiled.

    Attributes
    ----------
    legs : tuple of LegModel, length J
    sensor_names : tuple of str, length m
        The column order of a strain frame (all legs' sensors, leg by leg).
    sensor_leg : ndarray of int, shape (m,)
        Index of each sensor's leg.
    density_kg_m3 : float
    elevation_axis : ndarray, shape (3,)
        Axis the structure pitches about (global), for the self-weight term.
    gravity_m_s2 : float
    thermal_expansion_per_k : float
        The legs' ``alpha_s`` (1/K): their isotropic thermal strain, removed before
        the mechanical strain map when the temperature is known.
    """

    legs: tuple[LegModel, ...]
    sensor_names: tuple[str, ...]
    sensor_leg: NDArray[np.int64]
    density_kg_m3: float = 0.0
    elevation_axis: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    thermal_expansion_per_k: float = 0.0
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_config(cls, fbg: FbgSection, strain_model: StrainModel = "end-load") -> PlatformModel:
        """Compile the ``[fbg]`` section.

        Parameters
        ----------
        fbg : FbgSection
            The configuration's section (read here only).
        strain_model : {"end-load", "station"}
            Section strains from surface strains (module docstring).

        Returns
        -------
        PlatformModel

        Raises
        ------
        InputError
            ``fbg`` is None (the configuration has no ``[fbg]`` section) or an
            unknown strain model.
        """
        if fbg is None:
            raise InputError(
                "PlatformModel.from_config: the configuration has no [fbg] section "
                "(expected cfg.fbg of a configuration with one, e.g. seed-fbg-lab)"
            )
        if strain_model not in STRAIN_MODELS:
            raise InputError(
                f"strain model: expected one of {list(STRAIN_MODELS)}, got {strain_model!r}"
            )
        mat = fbg.material
        e, nu = float(mat.youngs_modulus_mpa), float(mat.poisson_ratio)
        g = e / (2 * (1 + nu))
        legs, names, leg_of = [], [], []
        for i, leg in enumerate(fbg.legs):
            geo = LegGeometry.from_config(leg)
            sens = [s for s in fbg.sensors if s.leg == leg.name]
            x = np.array(
                [s.x_mm if s.x_mm is not None else s.x_frac * geo.length_mm for s in sens],
                dtype=float,
            )
            ks = mat.shear_correction * g * geo.area_mm2
            legs.append(
                LegModel(
                    geo.name,
                    geo,
                    tuple(s.name for s in sens),
                    x,
                    np.array([s.theta_deg for s in sens], dtype=float),
                    np.array([s.beta_deg for s in sens], dtype=float),
                    nu,
                    e * geo.inertia_mm4 / ks,
                    strain_model,
                    e,
                    ks,
                    float(mat.density_kg_m3),
                )
            )
            names += [s.name for s in sens]
            leg_of += [i] * len(sens)
        return cls(
            tuple(legs),
            tuple(names),
            np.array(leg_of, dtype=np.int64),
            float(mat.density_kg_m3),
            np.asarray(fbg.twin.elevation_axis, dtype=float),
            float(fbg.twin.gravity_m_s2),
            float(mat.thermal_expansion_per_k),
        )

    # ------------------------------------------------------------ lookups

    @property
    def leg_names(self) -> tuple[str, ...]:
        """The legs' names, length J."""
        return tuple(leg.name for leg in self.legs)

    def sensor_index(self, name: str) -> int:
        """Column of a strain sensor in a strain frame.

        Parameters
        ----------
        name : str
            A strain sensor's name.

        Returns
        -------
        int
            Its column in ``sensor_names`` (the strain frames' order).

        Raises
        ------
        InputError
            An unknown name.
        """
        try:
            return self.sensor_names.index(name)
        except ValueError:
            raise InputError(
                f"sensor {name!r} is not a strain sensor of the model; "
                f"expected one of {list(self.sensor_names)}"
            ) from None

    def leg_index(self, name: str) -> int:
        """Index of a leg by name.

        Parameters
        ----------
        name : str
            A leg's name.

        Returns
        -------
        int
            Its index in ``leg_names`` (the legs' axis of the results).

        Raises
        ------
        InputError
            An unknown name.
        """
        try:
            return self.leg_names.index(name)
        except ValueError:
            raise InputError(
                f"leg {name!r} is not in the model; expected one of {list(self.leg_names)}"
            ) from None

    @property
    def end_points_mm(self) -> FloatArray:
        """Initial end-node positions, global (mm), (J, 3)."""
        return np.array([leg.end_mm for leg in self.legs])

    @property
    def platform2antenna_nominal(self) -> FloatArray:
        """The platform frame at rest: at the centroid of the end nodes with the
        global (antenna) frame's axes, pose ``(x_mm, y_mm, z_mm, rx_deg, ry_deg,
        rz_deg)``, (6,)."""
        return np.concatenate([self.end_points_mm.mean(0), np.zeros(3)])

    def gravity_change(self, elevation_deg: ArrayLike) -> FloatArray:
        """Gravity change since pitch 0 for the self-weight term.

        Parameters
        ----------
        elevation_deg : array_like, shape (A,)
            Pitch (elevation) angles, deg (docs/conventions.md).

        Returns
        -------
        ndarray, shape (A, 3)
            Change of the gravity vector in the antenna frame, m/s^2
            (:func:`~antenna_metrology.fbg.gravity_change` with the model's axis).
        """
        return gravity_change(elevation_deg, self.elevation_axis, self.gravity_m_s2)

    # ----------------------------------------------------------- operators

    def linear_operator(self) -> FloatArray:
        """Platform displacement to first order from all strains (Eq. 14-15, A1).

        The least-squares small rigid motion ``delta_j = dU + theta x p_j`` of
        the end nodes, composed with every leg's end operator: one matrix from
        all strains to the pose, for the fast path. Its error against the rigid
        fit is second order (``theta^2 |p| / 2``: 0.01 mm at 0.27 deg over 1 m).

        Returns
        -------
        ndarray, shape (6, m)
            ``[dU (mm), rotation (deg)]`` per strain (dimensionless).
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
