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

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.models import FbgSection
from ..errors import InputError
from .model import PlatformModel

__all__ = ["ForwardResult", "gravity_change", "gravity_vector", "solve_structure"]


def _pynite():
    try:
        from Pynite import FEModel3D
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError(
            "the forward model needs PyNiteFEA: pip install 'antenna-metrology[fem]'"
        ) from None
    return FEModel3D


def gravity_vector(pitch_deg: float, axis: ArrayLike, g_m_s2: float) -> NDArray[np.float64]:
    """Gravity acceleration in the global frame (m/s^2) at a pitch angle."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return -g_m_s2 * Rotation.from_rotvec(-np.deg2rad(pitch_deg) * a).apply([0.0, 0.0, 1.0])


def gravity_change(twin, pitch_deg: ArrayLike) -> NDArray[np.float64]:
    """Change of the gravity vector since pitch 0 (the reference state), (A, 3) in m/s^2:
    what the legs' self-weight term of :func:`.solve.solve_platform` needs."""
    g0 = gravity_vector(0.0, twin.elevation_axis, twin.gravity_m_s2)
    return np.array(
        [
            gravity_vector(a, twin.elevation_axis, twin.gravity_m_s2) - g0
            for a in np.atleast_1d(np.asarray(pitch_deg, dtype=float))
        ]
    ).reshape(-1, 3)


@dataclass
class ForwardResult:
    """Truth of the forward model at each pitch angle (A angles, J legs, m sensors)."""

    pitch_deg: NDArray[np.float64]
    end_displacement: NDArray[np.float64]  # (A, J, 6): mm and rad, global
    strain: NDArray[np.float64]  # (A, m), sensor order of PlatformModel
    platform_pose: NDArray[np.float64]  # (A, 6): rigid fit of the end nodes (mm, deg)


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
    """Surface strain from stress resultants by beam elasticity (see module docstring)."""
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
    fbg: FbgSection,
    pitch_deg: ArrayLike,
    *,
    reference_pitch_deg: float = 0.0,
    self_weight: bool = True,
) -> ForwardResult:
    """Run the forward model at each pitch; results relative to ``reference_pitch_deg``.

    Units inside PyNite: N, mm, MPa.
    """
    fem_cls = _pynite()
    model_p = PlatformModel.from_config(fbg)
    mat = fbg.material
    tw = fbg.twin
    e = mat.youngs_modulus_mpa
    nu = mat.poisson_ratio
    gmod = e / (2 * (1 + nu))
    angles = np.atleast_1d(np.asarray(pitch_deg, dtype=float))
    all_angles = np.concatenate([[reference_pitch_deg], angles])
    n_legs = len(fbg.legs)
    ends = np.array([leg.end_mm for leg in fbg.legs], dtype=float)
    centre = ends.mean(0)
    payload_at = centre + np.asarray(tw.payload_offset_mm)
    disp = np.zeros((len(all_angles), n_legs, 6))
    strain = np.zeros((len(all_angles), len(model_p.sensor_names)))
    for a_i, pitch in enumerate(all_angles):
        fem = fem_cls()
        fem.add_material("leg", e, gmod, nu, mat.density_kg_m3 * 1e-9)
        fem.add_material(
            "rigid", e * tw.platform_stiffness_factor, gmod * tw.platform_stiffness_factor, nu, 0.0
        )
        secs = {}
        for leg in fbg.legs:
            r = leg.radius_mm
            key = f"leg-r{r}"
            if key not in secs:
                fem.add_section(
                    key, np.pi * r**2, np.pi * r**4 / 4, np.pi * r**4 / 4, np.pi * r**4 / 2
                )
                secs[key] = r
        r_max = max(leg.radius_mm for leg in fbg.legs)
        fem.add_section(
            "rigid",
            4 * np.pi * r_max**2,
            16 * np.pi * r_max**4 / 4,
            16 * np.pi * r_max**4 / 4,
            16 * np.pi * r_max**4 / 2,
        )
        for j, leg in enumerate(fbg.legs):
            fem.add_node(f"B{j}", *leg.base_mm)
            fem.add_node(f"E{j}", *leg.end_mm)
            fem.def_support(f"B{j}", True, True, True, True, True, True)
        for j, leg in enumerate(fbg.legs):
            fem.add_member(f"L{j}", f"B{j}", f"E{j}", "leg", f"leg-r{leg.radius_mm}")
        # the platform: a stiff ring through the end nodes and spokes to its centre
        centre_node = "C"
        if n_legs == 1:
            centre_node = "E0"
        else:
            fem.add_node("C", *centre)
            for j in range(n_legs):
                fem.add_member(f"S{j}", f"E{j}", "C", "rigid", "rigid")
                if n_legs > 2 or j == 0:
                    fem.add_member(f"R{j}", f"E{j}", f"E{(j + 1) % n_legs}", "rigid", "rigid")
        if np.linalg.norm(payload_at - centre) > 0:
            fem.add_node("P", *payload_at)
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
            for j, leg in enumerate(fbg.legs):
                w = mat.density_kg_m3 * 1e-9 * np.pi * leg.radius_mm**2 * grav  # N/mm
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
                leg_m.local2global.T
                @ (mat.density_kg_m3 * 1e-9 * np.pi * leg_m.leg.radius_mm**2 * grav)
                if self_weight
                else np.zeros(3)
            )
            forces = _section_forces(f1, q, leg_m.x_mm)
            cols = np.flatnonzero(model_p.sensor_leg == j)
            xtb = np.column_stack([leg_m.x_mm, leg_m.theta_deg, leg_m.beta_deg])
            strain[a_i, cols] = surface_strain_exact(forces, xtb, leg_m.leg.radius_mm, e, nu)
    disp_rel = disp[1:] - disp[0]
    strain_rel = strain[1:] - strain[0]
    from ..frames import pose_from_rt, umeyama

    p0 = ends
    fit = umeyama(np.broadcast_to(p0, (len(angles), *p0.shape)), p0 + disp_rel[..., :3])
    pose = pose_from_rt(fit.rotation, fit.translation_mm)
    return ForwardResult(angles, disp_rel, strain_rel, pose)
