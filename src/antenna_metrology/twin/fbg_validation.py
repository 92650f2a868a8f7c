"""The FBG chain against its forward model and against the paper (docs/fbg.md)."""

from __future__ import annotations

import tomllib
from typing import Any

import numpy as np

from ..config import example_text, parse_config
from ..config.models import FbgSection
from ..fbg.forward import gravity_change, solve_structure
from ..fbg.model import PlatformModel
from ..fbg.sensors import strains_from_wavelengths, temperature_histories
from ..fbg.simulate import simulate_readings
from ..fbg.solve import pivot_strains, solve_platform
from ..frames import POSE_FIELDS

__all__ = [
    "PAPER_TABLE2",
    "monte_carlo",
    "noise_free",
    "paper_table2",
    "seed_fbg",
    "wrong_temperature",
]

#: Zhao et al. 2019, Table 2: strains at pitch 30 deg; rows are the sensors in
#: Table 1 order (L/5: -120, 0, 120; 4L/5: -120, 0, 120), columns legs 1-4.
PAPER_TABLE2 = np.array(
    [
        [0.000079, 0.000112, -0.000172, -0.000166],
        [0.000019, 0.000028, 0.000049, 0.000053],
        [-0.000272, -0.00019, 0.000132, 0.000107],
        [-0.000335, -0.000295, 0.000263, 0.000261],
        [-0.000024, -0.000015, 0.000001, -0.000046],
        [0.000429, 0.000327, -0.000395, -0.000289],
    ]
)


def seed_fbg() -> FbgSection:
    return parse_config(tomllib.loads(example_text("seed-fbg-lab"))).fbg


def noise_free(fbg: FbgSection | None = None, pitch_deg=(15, 30, 45, 60, 75, 90)) -> dict:
    """Exact strains from the forward model through iFEM: end-node errors."""
    fbg = seed_fbg() if fbg is None else fbg
    truth = solve_structure(fbg, pitch_deg)
    model = PlatformModel.from_config(fbg)
    out: dict[str, Any] = {"pitch_deg": list(map(float, pitch_deg))}
    largest = float(np.abs(truth.end_displacement[..., :3]).max())
    out["largest_end_shift_mm"] = largest
    for label, g in (
        ("end-load model", None),
        ("with self-weight term", gravity_change(fbg.twin, pitch_deg)),
    ):
        r = solve_platform(model, truth.strain, g)
        err = np.abs(r.end_displacement[..., :3] - truth.end_displacement[..., :3]).max()
        perr = r.pose - truth.platform_pose
        out[label] = {
            "max_end_error_mm": float(err),
            "relative_to_largest": float(err / largest),
            "max_pose_error": {
                k: float(v) for k, v in zip(POSE_FIELDS, np.abs(perr).max(0), strict=True)
            },
        }
    out["truth_platform_pose"] = truth.platform_pose.tolist()
    out["truth_mean_shift_mm"] = truth.end_displacement[..., :3].mean(1).tolist()
    return out


def monte_carlo(
    fbg: FbgSection | None = None,
    pitch_deg=(30, 45, 60),
    *,
    wavelength_noise_pm: float = 1.0,
    temperature_noise_k: float = 0.1,
    repeats: int = 500,
    seed: int = 0,
) -> dict:
    """Noisy readings -> strains -> platform: error statistics per pitch angle."""
    fbg = seed_fbg() if fbg is None else fbg
    sim = simulate_readings(
        fbg,
        pitch_deg,
        wavelength_noise_pm=wavelength_noise_pm,
        temperature_noise_k=temperature_noise_k,
        repeats=repeats,
        seed=seed,
    )
    t = sim.temperatures
    temps = temperature_histories(t["t_s"], t["sensor"], t["temperature_c"])
    w = sim.wavelengths
    ss = strains_from_wavelengths(
        fbg, w["t_s"], w["sensor"], w["wavelength_nm"], temperatures=temps
    )
    model = PlatformModel.from_config(fbg)
    _, eps = pivot_strains(model, ss.t_s, ss.sensor, ss.strain)
    r = solve_platform(model, eps, sim.gravity_change_m_s2)
    truth_pose = np.repeat(sim.truth.platform_pose, repeats, axis=0)
    truth_shift = np.repeat(sim.truth.end_displacement[..., :3].mean(1), repeats, axis=0)
    out: dict[str, Any] = {
        "wavelength_noise_pm": wavelength_noise_pm,
        "temperature_noise_k": temperature_noise_k,
        "repeats": repeats,
        "peak_strain_microstrain": float(np.abs(sim.truth.strain).max() * 1e6),
        "per_pitch": {},
    }
    for a, pitch in enumerate(np.atleast_1d(pitch_deg)):
        sl = slice(a * repeats, (a + 1) * repeats)
        e_pose = r.pose[sl] - truth_pose[sl]
        e_shift = r.mean_shift_mm[sl] - truth_shift[sl]
        out["per_pitch"][float(pitch)] = {
            "truth_mean_shift_mm": sim.truth.end_displacement[a, :, :3].mean(0).tolist(),
            "shift_error_mean_mm": e_shift.mean(0).tolist(),
            "shift_error_std_mm": e_shift.std(0).tolist(),
            "pose_error_std": {
                k: float(v) for k, v in zip(POSE_FIELDS, e_pose.std(0), strict=True)
            },
            "pose_error_mean": {
                k: float(v) for k, v in zip(POSE_FIELDS, e_pose.mean(0), strict=True)
            },
        }
    return out


def wrong_temperature(fbg: FbgSection | None = None, error_k: float = 1.0) -> dict:
    """Platform error when the legs' temperature is off by ``error_k`` (all legs,
    then one leg): propagated through the linear chain exactly."""
    fbg = seed_fbg() if fbg is None else fbg
    model = PlatformModel.from_config(fbg)
    per_k = fbg.fibre.thermo_optic_per_k / (1 - fbg.fibre.photoelastic_pe)  # strain per K
    out: dict[str, Any] = {"strain_error_per_k_microstrain": per_k * 1e6}
    for label, legs in (("all legs", list(range(len(model.legs)))), ("leg 1 only", [0])):
        eps = np.zeros((1, len(model.sensor_names)))
        for j in legs:
            eps[0, model.sensor_leg == j] = -per_k * error_k
        r = solve_platform(model, eps)
        out[label] = {
            "mean_shift_mm": r.mean_shift_mm[0].tolist(),
            "pose": {k: float(v) for k, v in zip(POSE_FIELDS, r.pose[0], strict=True)},
        }
    return out


def paper_table2(fbg: FbgSection | None = None) -> dict:
    """The paper's Table 2 strains (pitch 30 deg) through our model, twice: with
    the Table 1 placement (L/5 sensor 2 at beta 0) and as Table 2's rows label
    it (beta 45)."""
    fbg = seed_fbg() if fbg is None else fbg
    out: dict[str, Any] = {
        "paper_table3_ifem_30deg_mm": [0.03, -0.59, 0.0],
        "paper_table4_ifem_30deg_deg": [1.619, -0.013, 0.0],
    }
    for label, beta in (("table1 placement", 0.0), ("table2 labels", 45.0)):
        sensors = [
            s.model_copy(update={"beta_deg": beta}) if s.name.endswith("-b") else s
            for s in fbg.sensors
        ]
        f2 = fbg.model_copy(update={"sensors": sensors})
        model = PlatformModel.from_config(f2)
        eps = np.zeros((1, len(model.sensor_names)))
        for j in range(4):
            eps[0, model.sensor_leg == j] = PAPER_TABLE2[:, j]
        r = solve_platform(model, eps)
        out[label] = {
            "condition": [leg.condition() for leg in model.legs],
            "mean_shift_mm": r.mean_shift_mm[0].tolist(),
            "pose": {k: float(v) for k, v in zip(POSE_FIELDS, r.pose[0], strict=True)},
            "end_shift_mm": r.end_displacement[0, :, :3].tolist(),
        }
    return out
