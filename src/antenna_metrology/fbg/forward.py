"""Forward reference model of the leg structure, built with PyNiteFEA (``fem`` extra).

The seed's lab structure (Zhao et al. 2019, Sec. 1 and Fig. 2; the figures are
missing, so the geometry is the configuration's): legs clamped at their bases on
the main reflector, their end nodes joined by a fixed platform modelled as
members ``platform_stiffness_factor`` times stiffer than a leg, the payload
(37.5 kg subreflector) on a node at ``payload_offset_mm`` above the platform
centre, leg self-weight as distributed loads. Gravity turns with the pitch angle
about ``elevation_axis``: at pitch ``a`` it is ``-g Rot(axis, -a) e_z``
(pointing down -z at a = 0).

Truth comes out two ways:

* end-node displacements and rotations (PyNite's nodal results);
* surface strains at the sensors, from the member's section forces and exact
  elasticity on the circular section, independent of the iFEM's assumptions:
  ``eps_xx = N/EA + z My/EI - y Mz/EI`` and the surface shear from torsion
  (``T R / J``) and from transverse shear (``(1 + 2 nu)/(1 + nu) V / A`` at the
  neutral axis, varying as the cosine around the section: the Saint-Venant
  solution for a solid circle, not the Timoshenko average the iFEM assumes).

PyNite's frame element is Euler-Bernoulli (no shear deflection: 0.03 % of the
bending deflection for these legs, L/d = 50).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..frames import pose_from_rt, umeyama
from ..results import Result
from .gravity import STANDARD_GRAVITY_M_S2, gravity_change, gravity_vector
from .model import PlatformModel

if TYPE_CHECKING:
    from ..config.models import FbgSection

__all__ = [
    "ForwardResult",
    "StructureModel",
    "gravity_change",
    "gravity_vector",
    "solve_structure",
    "surface_strain_exact",
]

FloatArray = NDArray[np.float64]


def _pynite():
    try:
        from Pynite import FEModel3D
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError(
            "the forward model needs PyNiteFEA: pip install 'antenna-metrology[fem]'"
        ) from None
    return FEModel3D


@dataclass(frozen=True, eq=False)
class StructureModel:
    """The lab structure for the forward model, compiled from ``[fbg]`` (with ``[fbg.twin]``).

    Attributes
    ----------
    platform : PlatformModel
        Legs, sensors and their frames (the sensors' positions are where the
        forward model gives its truth strains).
    youngs_modulus_mpa, poisson_ratio, density_kg_m3 : float
        Leg material (MPa, -, kg/m^3).
    payload_mass_kg, platform_mass_kg : float
        Subreflector payload on its node and the platform's own mass on the centre.
    payload_offset_mm : ndarray, shape (3,)
        Payload node relative to the centroid of the end nodes, global (mm).
    gravity_m_s2 : float
    elevation_axis : ndarray, shape (3,)
        Axis gravity turns about as the structure pitches (global).
    platform_stiffness_factor : float
        Platform members' stiffness relative to a leg's material.
    thermal_expansion_per_k : float
        The legs' ``alpha_s`` (1/K), for the twin's thermal strain (:mod:`.simulate`).
    """

    platform: PlatformModel
    youngs_modulus_mpa: float
    poisson_ratio: float
    density_kg_m3: float
    payload_mass_kg: float = 37.5
    platform_mass_kg: float = 0.0
    payload_offset_mm: FloatArray = field(default_factory=lambda: np.zeros(3))
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    elevation_axis: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    platform_stiffness_factor: float = 1000.0
    thermal_expansion_per_k: float = 0.0

    @classmethod
    def from_config(cls, fbg: FbgSection | None) -> StructureModel:
        """Compile the ``[fbg]`` section (material, legs, sensors, ``[fbg.twin]`` loads).

        Parameters
        ----------
        fbg : FbgSection
            ``cfg.fbg``.

        Returns
        -------
        StructureModel

        Raises
        ------
        InputError
            ``fbg`` is None (no ``[fbg]`` section).
        """
        if fbg is None:
            raise InputError("StructureModel.from_config: the configuration has no [fbg] section")
        mat, tw = fbg.material, fbg.twin
        return cls(
            PlatformModel.from_config(fbg),
            float(mat.youngs_modulus_mpa),
            float(mat.poisson_ratio),
            float(mat.density_kg_m3),
            float(tw.payload_mass_kg),
            float(tw.platform_mass_kg),
            np.asarray(tw.payload_offset_mm, dtype=float),
            float(tw.gravity_m_s2),
            np.asarray(tw.elevation_axis, dtype=float),
            float(tw.platform_stiffness_factor),
            float(mat.thermal_expansion_per_k),
        )

    def gravity_change(self, pitch_deg: ArrayLike) -> FloatArray:
        """Gravity change since pitch 0.

        Parameters
        ----------
        pitch_deg : array_like, shape (A,)
            Pitch (elevation) angles, deg.

        Returns
        -------
        ndarray, shape (A, 3)
            Change of the gravity vector in the antenna frame, m/s^2
            (:func:`~antenna_metrology.fbg.gravity_change`).
        """
        return gravity_change(pitch_deg, self.elevation_axis, self.gravity_m_s2)


@dataclass
class ForwardResult(Result):
    """Truth of the forward model at each pitch angle (A angles, J legs, m sensors),
    relative to the reference pitch.

    Attributes
    ----------
    pitch_deg : ndarray, shape (A,)
    end_shift_mm : ndarray, shape (A, J, 3)
        End-node displacements, global (mm).
    end_rotation_deg : ndarray, shape (A, J, 3)
        End-node rotations, small-rotation vector components about global x, y, z (deg).
    strain : ndarray, shape (A, m)
        Surface strains at the sensors (dimensionless), ``PlatformModel.sensor_names`` order.
    platform_displacement : ndarray, shape (A, 6)
        Rigid fit ``(dU, R1)`` of the end nodes, global (mm, deg), as
        :attr:`~.solve.PlatformResult.platform_displacement`.
    """

    pitch_deg: FloatArray
    end_shift_mm: FloatArray
    end_rotation_deg: FloatArray
    strain: FloatArray
    platform_displacement: FloatArray

    @property
    def mean_end_shift_mm(self) -> FloatArray:
        """Eq. 18 on the truth: the mean end-node shift, (A, 3) (mm)."""
        return self.end_shift_mm.mean(axis=1)


def _section_forces(f_local: NDArray, q_local: NDArray, x: NDArray):
    """Stress resultants on the +x face at positions x from end-1 forces.

    ``f_local``: forces and moments the node exerts on the member at end 1
    (local axes); ``q_local``: distributed load per length (local axes).
    Returns N, Vy, Vz, T, My, Mz (vector components on the +x face), each (len(x),).
    """
    f1, m1 = f_local[:3], f_local[3:6]
    ex = np.array([1.0, 0.0, 0.0])
    force = -f1[None, :] - x[:, None] * q_local[None, :]
    mom = (
        -m1[None, :]
        + x[:, None] * np.cross(ex, f1)[None, :]
        + 0.5 * x[:, None] ** 2 * np.cross(ex, q_local)[None, :]
    )
    return force[:, 0], force[:, 1], force[:, 2], mom[:, 0], mom[:, 1], mom[:, 2]


def surface_strain_exact(forces, x_theta_beta, radius_mm, e_mpa, nu):
    """Surface strain from stress resultants by beam elasticity (see module docstring).

    Parameters
    ----------
    forces : tuple of 6 ndarray, each shape (m,)
        ``N, Vy, Vz, T, My, Mz`` on the +x face at the sensors (N, N mm).
    x_theta_beta : ndarray, shape (m, 3)
        Sensor ``x_mm, theta_deg, beta_deg``.
    radius_mm, e_mpa, nu : float

    Returns
    -------
    ndarray, shape (m,)
        Surface strain along each sensor (dimensionless).
    """
    n, vy, vz, t, my, mz = forces
    th = np.deg2rad(x_theta_beta[:, 1])
    be = np.deg2rad(x_theta_beta[:, 2])
    r = radius_mm
    area, inertia, polar = np.pi * r**2, np.pi * r**4 / 4, np.pi * r**4 / 2
    g = e_mpa / (2 * (1 + nu))
    y, z = r * np.cos(th), r * np.sin(th)
    eps_xx = n / (e_mpa * area) + z * my / (e_mpa * inertia) - y * mz / (e_mpa * inertia)
    kappa = (1 + 2 * nu) / (1 + nu)
    tau_t = t * r / polar + kappa * (vz / area) * np.cos(th) - kappa * (vy / area) * np.sin(th)
    gam = tau_t / g
    c, s = np.cos(be), np.sin(be)
    return (c * c - nu * s * s) * eps_xx + s * c * gam


def solve_structure(
    structure: StructureModel,
    pitch_deg: ArrayLike,
    *,
    reference_pitch_deg: float = 0.0,
    self_weight: bool = True,
) -> ForwardResult:
    """Run the forward model (PyNite) at each pitch; results relative to the reference.

    Parameters
    ----------
    structure : StructureModel
        Compiled with :meth:`StructureModel.from_config`.
    pitch_deg : array_like, shape (A,) or scalar
        Pitch angles (deg).
    reference_pitch_deg : float
        The state the displacements and strains are relative to (deg).
    self_weight : bool
        Load the legs with their own weight (distributed).

    Returns
    -------
    ForwardResult
        Units inside PyNite: N, mm, MPa.

    Raises
    ------
    InputError
        A non-finite angle, or no angle.
    """
    ang = np.atleast_1d(np.asarray(pitch_deg, dtype=float)).reshape(-1)
    if ang.size == 0 or not np.isfinite(ang).all() or not np.isfinite(reference_pitch_deg):
        raise InputError(f"pitch_deg: expected finite angles (deg), got {ang.tolist()}")
    fem_cls = _pynite()
    model_p = structure.platform
    tw = structure
    e = structure.youngs_modulus_mpa
    nu = structure.poisson_ratio
    rho = structure.density_kg_m3
    gmod = e / (2 * (1 + nu))
    angles = np.atleast_1d(np.asarray(pitch_deg, dtype=float)).reshape(-1)
    all_angles = np.concatenate([[reference_pitch_deg], angles])
    legs = model_p.legs
    n_legs = len(legs)
    ends = model_p.end_points_mm
    centre = ends.mean(0)
    payload_at = centre + np.asarray(tw.payload_offset_mm)
    disp = np.zeros((len(all_angles), n_legs, 6))
    strain = np.zeros((len(all_angles), len(model_p.sensor_names)))
    for a_i, pitch in enumerate(all_angles):
        fem = fem_cls()
        fem.add_material("leg", e, gmod, nu, rho * 1e-9)
        fem.add_material(
            "rigid", e * tw.platform_stiffness_factor, gmod * tw.platform_stiffness_factor, nu, 0.0
        )
        secs = {}
        for leg in legs:
            r = leg.radius_mm
            key = f"leg-r{r}"
            if key not in secs:
                fem.add_section(
                    key, np.pi * r**2, np.pi * r**4 / 4, np.pi * r**4 / 4, np.pi * r**4 / 2
                )
                secs[key] = r
        r_max = max(leg.radius_mm for leg in legs)
        fem.add_section(
            "rigid",
            4 * np.pi * r_max**2,
            16 * np.pi * r_max**4 / 4,
            16 * np.pi * r_max**4 / 4,
            16 * np.pi * r_max**4 / 2,
        )
        for j, leg in enumerate(legs):
            fem.add_node(f"B{j}", *map(float, leg.base_mm))
            fem.add_node(f"E{j}", *map(float, leg.end_mm))
            fem.def_support(f"B{j}", True, True, True, True, True, True)
        for j, leg in enumerate(legs):
            fem.add_member(f"L{j}", f"B{j}", f"E{j}", "leg", f"leg-r{leg.radius_mm}")
        # the platform: a stiff ring through the end nodes and spokes to its centre
        centre_node = "C"
        if n_legs == 1:
            centre_node = "E0"
        else:
            fem.add_node("C", *map(float, centre))
            for j in range(n_legs):
                fem.add_member(f"S{j}", f"E{j}", "C", "rigid", "rigid")
                if n_legs > 2 or j == 0:
                    fem.add_member(f"R{j}", f"E{j}", f"E{(j + 1) % n_legs}", "rigid", "rigid")
        if np.linalg.norm(payload_at - centre) > 0:
            fem.add_node("P", *map(float, payload_at))
            fem.add_member("PC", centre_node, "P", "rigid", "rigid")
            load_node = "P"
        else:
            load_node = centre_node
        grav = gravity_vector(pitch, tw.elevation_axis, tw.gravity_m_s2)  # m/s^2
        weight = tw.payload_mass_kg * grav  # N
        for k, d in enumerate(("FX", "FY", "FZ")):
            fem.add_node_load(load_node, d, float(weight[k]))
            if tw.platform_mass_kg:
                fem.add_node_load(centre_node, d, float(tw.platform_mass_kg * grav[k]))
        if self_weight:
            for j, leg in enumerate(legs):
                w = rho * 1e-9 * np.pi * leg.radius_mm**2 * grav  # N/mm
                for k, d in enumerate(("FX", "FY", "FZ")):
                    if w[k] != 0:
                        fem.add_member_dist_load(f"L{j}", d, float(w[k]), float(w[k]))
        fem.analyze_linear(check_statics=False)
        for j in range(n_legs):
            node = fem.nodes[f"E{j}"]
            c = "Combo 1"
            disp[a_i, j] = [node.DX[c], node.DY[c], node.DZ[c], node.RX[c], node.RY[c], node.RZ[c]]
            mem = fem.members[f"L{j}"]
            t_pyn = np.asarray(mem.T())[:3, :3]  # rows: PyNite local axes in global
            f_loc = np.asarray(mem.f(c)).ravel()
            leg_m = model_p.legs[j]
            # PyNite local -> global -> our leg frame (columns of local2global)
            to_ours = leg_m.local2global.T @ t_pyn.T
            f1 = np.concatenate([to_ours @ f_loc[:3], to_ours @ f_loc[3:6]])
            q = (
                leg_m.local2global.T @ (rho * 1e-9 * np.pi * leg_m.radius_mm**2 * grav)
                if self_weight
                else np.zeros(3)
            )
            forces = _section_forces(f1, q, leg_m.x_mm)
            cols = np.flatnonzero(model_p.sensor_leg == j)
            xtb = np.column_stack([leg_m.x_mm, leg_m.theta_deg, leg_m.beta_deg])
            strain[a_i, cols] = surface_strain_exact(forces, xtb, leg_m.radius_mm, e, nu)
    disp_rel = disp[1:] - disp[0]
    strain_rel = strain[1:] - strain[0]
    p0 = ends
    fit = umeyama(np.broadcast_to(p0, (len(angles), *p0.shape)), p0 + disp_rel[..., :3])
    pose = pose_from_rt(fit.rotation, fit.translation_mm)
    return ForwardResult(angles, disp_rel[..., :3], np.rad2deg(disp_rel[..., 3:]), strain_rel, pose)
